import os
import shutil
import zipfile

import numpy as np
import pytest

from pairgs_ros import cache
from pairgs_ros.cache import SegmentationModel, cache_path, check_cache_dir
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.params import PairGSParams
from pairgs_ros.pipeline import build
from pairgs_ros.cluster_tree import ClusterTree


def _model():
    tree = ClusterTree(4, parent=[-1, 0], level=[1, 2], threshold=[0.6, 0.7], member_start=[0, 4, 6],
                       member_index=[0, 1, 2, 3, 0, 1], thresholds=[0.6, 0.7])
    return SegmentationModel(tree=tree, node_features=np.eye(2, 3, dtype=np.float32), node_valid=np.ones(2, bool),
                             encoder="minilm:all-MiniLM-L6-v2", params=PairGSParams(),
                             gaussian_weight=np.arange(4, dtype=np.float32),
                             view_centres=np.ones((4, 3), np.float32), key="abc")


def test_save_load_round_trip(tmp_path):
    _model().save(tmp_path / "m.npz")
    again = SegmentationModel.load(tmp_path / "m.npz")
    assert again.key == "abc" and again.params == PairGSParams() and again.tree.parent.tolist() == [-1, 0]
    np.testing.assert_array_equal(again.node_features, np.eye(2, 3))
    np.testing.assert_array_equal(again.gaussian_weight, np.arange(4))


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty", "other npz"])
def test_any_unreadable_file_is_one_pairgs_error(tmp_path, damage):
    path = tmp_path / "m.npz"
    _model().save(path)
    data = path.read_bytes()
    if damage == "truncate":  # an interrupted copy
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":  # one flipped bit inside a stored array: a CRC error
        at = data.index(b"model_meta") + 200
        path.write_bytes(data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1:])
    elif damage == "garbage":
        path.write_bytes(b"\x00garbage" * 50)
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        np.savez(path, x=np.arange(3))
    with pytest.raises(PairGSError) as caught:
        SegmentationModel.load(path)
    assert str(path) in str(caught.value) and "\n" not in str(caught.value)
    assert "pickle" not in str(caught.value)


def test_flip_really_breaks_the_crc(tmp_path):
    path = tmp_path / "m.npz"
    _model().save(path)
    data = path.read_bytes()
    at = data.index(b"model_meta") + 200
    path.write_bytes(data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1:])
    with zipfile.ZipFile(path) as archive:
        assert archive.testzip() is not None


def test_two_scenes_share_a_cache_folder(toy_scene_dir, tmp_path):
    folder, _ = toy_scene_dir
    first, second = tmp_path / "first", tmp_path / "second"
    for copy in (first, second):
        shutil.copytree(folder, copy, ignore=shutil.ignore_patterns(".pairgs_cache"))
    shared = str(tmp_path / "cache")
    models = [build(scene, cache_dir=shared, progress=False) for scene in (first, second)]
    assert models[0].info["cache"] != models[1].info["cache"]
    assert sorted(os.listdir(shared)) == sorted(os.path.basename(m.info["cache"]) for m in models)
    for scene, model in zip((first, second), models):  # both still cached: loaded, not rebuilt
        again = build(scene, cache_dir=shared, progress=False)
        assert again.info["cache"] == model.info["cache"] and again.timings == model.timings


def test_an_algorithm_change_makes_the_cache_stale(toy_scene_dir, tmp_path, monkeypatch):
    folder, _ = toy_scene_dir
    model = build(folder, cache_dir=str(tmp_path), progress=False)
    monkeypatch.setattr(cache, "ALGORITHM_VERSION", cache.ALGORITHM_VERSION + "-changed")
    with pytest.warns(UserWarning, match="stale cache"):
        rebuilt = build(folder, cache_dir=str(tmp_path), progress=False)
    assert rebuilt.key != model.key and rebuilt.info["cache"] == model.info["cache"]


def test_cache_path_depends_on_scene_and_parameters(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = discover(tmp_path / "a"), discover(tmp_path / "b")
    paths = {cache_path("c", a, PairGSParams()), cache_path("c", b, PairGSParams()),
             cache_path("c", a, PairGSParams(k=8)), cache_path("c", a, PairGSParams(variant="fast"))}
    assert len(paths) == 4


def test_cache_dir_must_be_writable_before_any_work(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(PairGSError, match="is a file"):
        check_cache_dir(str(tmp_path / "file" / "models"))
    readonly = tmp_path / "ro"
    readonly.mkdir()
    readonly.chmod(0o555)
    try:
        if os.access(readonly, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        with pytest.raises(PairGSError, match="not writable"):
            check_cache_dir(str(readonly / "models"))
    finally:
        readonly.chmod(0o755)
    check_cache_dir(str(tmp_path / "new" / "deeper"))  # creatable: fine
