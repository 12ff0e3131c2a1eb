import json
import os
import shutil

import pytest
from conftest import random_scene

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.reader import read_cameras
from pairgs_ros.io.discovery import discover
from pairgs_ros.io.scene import write_ply


def test_discover_latest_iteration_and_cameras(tmp_path):
    for iteration in (7000, 30000, 900):
        write_ply(random_scene(n=3), tmp_path / "point_cloud" / f"iteration_{iteration}" / "point_cloud.ply")
    (tmp_path / "cameras.json").write_text("[]")
    (tmp_path / "language_features").mkdir()
    files = discover(tmp_path)
    assert files.gaussians.endswith("iteration_30000/point_cloud.ply")
    assert files.cameras.endswith("cameras.json")
    assert files.features.endswith("language_features")


def test_explicit_files_win(tmp_path):
    write_ply(random_scene(n=3), tmp_path / "point_cloud.ply")
    files = discover(tmp_path, gaussians="/elsewhere/x.ply")
    assert files.gaussians == "/elsewhere/x.ply" and files.cameras is None and files.features is None
    assert discover(tmp_path).gaussians.endswith("point_cloud.ply")


def test_colmap_sparse_folder(tmp_path, real_data):
    (tmp_path / "sparse" / "0").mkdir(parents=True)
    shutil.copy(real_data / "snowmiku_colmap_cameras.bin", tmp_path / "sparse" / "0" / "cameras.bin")
    files = discover(tmp_path)
    assert files.cameras.endswith("sparse/0")
    with pytest.raises(PairGSError, match="missing images.bin"):
        read_cameras(files.cameras)


def test_missing_scene_folder(tmp_path):
    with pytest.raises(PairGSError, match="scene folder does not exist"):
        discover(tmp_path / "nope")


def _touch(path, data=b"x"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _sog_meta(folder):
    return _touch(folder / "meta.json", json.dumps({"version": 2, "means": {"files": ["m.webp"]},
                                                    "quats": {"files": ["q.webp"]}}).encode())


def test_discover_iteration_splat_of_any_format(tmp_path):
    _touch(tmp_path / "point_cloud" / "iteration_7000" / "point_cloud.ply")
    _touch(tmp_path / "point_cloud" / "iteration_30000" / "point_cloud.splat")
    _touch(tmp_path / "point_cloud" / "iteration_30000" / "point_cloud.spz")
    assert discover(tmp_path).gaussians.endswith("iteration_30000/point_cloud.spz")
    _touch(tmp_path / "point_cloud" / "iteration_30000" / "point_cloud.compressed.ply")
    assert discover(tmp_path).gaussians.endswith("iteration_30000/point_cloud.compressed.ply")
    _touch(tmp_path / "point_cloud.ply")  # the iteration folder wins over the root
    assert discover(tmp_path).gaussians.endswith("iteration_30000/point_cloud.compressed.ply")


def test_discover_root_splat_order(tmp_path):
    _touch(tmp_path / "sparse_pc.ply")
    assert discover(tmp_path).gaussians is None
    _touch(tmp_path / "other.ply")
    assert discover(tmp_path).gaussians.endswith("other.ply")
    _touch(tmp_path / "b.splat")
    assert discover(tmp_path).gaussians.endswith("b.splat")
    _touch(tmp_path / "z.spz")
    assert discover(tmp_path).gaussians.endswith("z.spz")
    _sog_meta(tmp_path / "sog_folder")
    assert discover(tmp_path).gaussians.endswith("sog_folder")
    _touch(tmp_path / "y.sog")
    _touch(tmp_path / "x.sog")
    with pytest.warns(UserWarning, match="2 splat files of one kind; using x.sog, passing over 1"):
        assert discover(tmp_path).gaussians.endswith("x.sog")
    _touch(tmp_path / "scene.compressed.ply")
    assert discover(tmp_path).gaussians.endswith("scene.compressed.ply")
    _touch(tmp_path / "splat.ply")
    assert discover(tmp_path).gaussians.endswith("splat.ply")
    _touch(tmp_path / "point_cloud.ply")
    assert discover(tmp_path).gaussians.endswith("point_cloud.ply")


def test_cache_key_covers_sog_planes(tmp_path):
    from pairgs_ros.cache import input_files

    sog = tmp_path / "sog"
    _sog_meta(sog)
    _touch(sog / "m.webp")
    _touch(sog / "q.webp")
    _touch(tmp_path / "cameras.json", b"[]")
    (tmp_path / "language_features").mkdir()
    files = discover(tmp_path)
    assert files.gaussians == str(sog)
    assert input_files(files)[:4] == [str(sog / "meta.json"), str(sog / "m.webp"), str(sog / "q.webp"),
                                      str(tmp_path / "cameras.json")]


def test_discovery_prefers_transforms_json_with_its_dataparser(tmp_path):
    _touch(tmp_path / "cameras.json", b"[]")
    _touch(tmp_path / "transforms.json", b"{}")
    assert discover(tmp_path).cameras.endswith("cameras.json")
    _touch(tmp_path / "dataparser_transforms.json", b"{}")
    assert discover(tmp_path).cameras.endswith("transforms.json")
    os.remove(tmp_path / "cameras.json")
    os.remove(tmp_path / "dataparser_transforms.json")
    assert discover(tmp_path).cameras.endswith("transforms.json")


def test_discovery_tells_the_formats_it_found(tmp_path):
    write_ply(random_scene(n=3), tmp_path / "scene.spz")  # content wins over the name
    _touch(tmp_path / "transforms.json", b"{}")
    files = discover(tmp_path)
    assert (files.gaussians_format, files.cameras_format) == ("ply", "transforms.json")
    _sog_meta(tmp_path / "sog")
    assert discover(tmp_path).gaussians_format == "sog"  # told by the sniff that found the folder
    (tmp_path / "sparse").mkdir()
    files = discover(tmp_path, gaussians=tmp_path / "missing.ply", cameras=tmp_path / "sparse")
    assert (files.gaussians_format, files.cameras_format) == (None, "colmap")  # reading says what is wrong
    assert discover(tmp_path / "sog", gaussians=tmp_path / "garbage").gaussians_format is None
