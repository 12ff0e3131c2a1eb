import shutil

import pytest
from conftest import random_scene

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover, read_cameras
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
