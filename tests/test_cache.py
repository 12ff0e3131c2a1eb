import os

import numpy as np
import pytest

from pairgs_ros import cache
from pairgs_ros.cache import SegmentationModel, cache_path, check_cache_dir, file_hashes
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.params import PairGSParams
from pairgs_ros.pipeline import build
from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.completion import CompletionGraph


def _model():
    tree = ClusterTree(4, parent=[-1, 0], level=[1, 2], threshold=[0.6, 0.7], member_start=[0, 4, 6],
                       member_index=[0, 1, 2, 3, 0, 1], thresholds=[0.6, 0.7])
    return SegmentationModel(tree=tree, node_features=np.eye(2, 3, dtype=np.float32), node_valid=np.ones(2, bool),
                             encoder="minilm:all-MiniLM-L6-v2", params=PairGSParams(),
                             gaussian_weight=np.arange(4, dtype=np.float32),
                             view_centres=np.ones((4, 3), np.float32), key="abc",
                             completion=CompletionGraph(loose=np.array([3]), features=np.eye(4, 2, dtype=np.float16),
                                                        edge_a=np.array([2], np.int32), edge_b=np.array([3], np.int32),
                                                        affinity=np.array([0.5], np.float16),
                                                        link_a=np.array([1], np.int32),
                                                        link_b=np.array([0], np.int32),
                                                        anchor=np.array([2], np.int32),
                                                        anchor_affinity=np.array([0.5], np.float16),
                                                        oversized=np.array([False, False, True, False]),
                                                        neighbours=np.array([[0, 1] + [-1] * 6], np.int32),
                                                        in_plane=np.arange(8)[None] == 0),
                             input_hashes={"/scene/a.ply": {"stat": [1, 2, 3, 4, 5], "hashed_ns": 6, "sha256": "f"}})


def test_save_load_round_trip(tmp_path):
    _model().save(tmp_path / "m.npz")
    again = SegmentationModel.load(tmp_path / "m.npz")
    assert again.key == "abc" and again.params == PairGSParams() and again.tree.parent.tolist() == [-1, 0]
    assert again.input_hashes == _model().input_hashes
    np.testing.assert_array_equal(again.node_features, np.eye(2, 3))
    np.testing.assert_array_equal(again.gaussian_weight, np.arange(4))
    assert again.completion.loose.tolist() == [3] and again.completion.affinity.tolist() == [0.5]
    assert again.completion.link_a.tolist() == [1] and again.completion.link_b.tolist() == [0]
    np.testing.assert_array_equal(again.completion.features, np.eye(4, 2))
    assert again.completion.oversized.tolist() == [False, False, True, False]
    np.testing.assert_array_equal(again.completion.neighbours, _model().completion.neighbours)
    np.testing.assert_array_equal(again.completion.in_plane, _model().completion.in_plane)


def test_an_older_models_missing_completion_arrays_make_it_stale_and_a_current_one_lacking_them_is_refused(
        tmp_path, monkeypatch):
    path = tmp_path / "m.npz"
    _model().save(path)
    arrays = dict(np.load(path))
    newer = ("completion_neighbours", "completion_in_plane")  # what a version-6 model lacks
    # a version-8 model that kept its links among the edges lacks the links' own fields
    links = ("completion_link_a", "completion_link_b")
    for dropped in (newer, links, [name for name in arrays if name.startswith("completion_")]):
        monkeypatch.setattr(cache, "ALGORITHM_VERSION", cache.ALGORITHM_VERSION + "-next")  # the model: older
        np.savez(path, **{name: value for name, value in arrays.items() if name not in dropped})
        assert SegmentationModel.load(path).completion is None  # loads: its key makes it stale, rebuilt
        monkeypatch.undo()
        with pytest.raises(PairGSError, match=f"model file lacks {dropped[0]}"):
            SegmentationModel.load(path)


def test_stored_nearest_members_that_do_not_fit_are_one_line_errors(tmp_path):
    path = tmp_path / "m.npz"
    _model().save(path)
    arrays = dict(np.load(path))
    np.savez(path, **{**arrays, "completion_neighbours": np.zeros((3, 8), np.int32)})
    with pytest.raises(PairGSError, match=r"m.npz: model field completion_neighbours is not \(1, 8\)"):
        SegmentationModel.load(path)


@pytest.mark.parametrize("name, value, message", [
    ("completion_loose", np.array([0, 7]), "completion_loose is not sorted distinct Gaussian indices in 0 … 3"),
    ("completion_edge_a", np.array([99], np.int32), r"completion_edge_a is not \(1,\) Gaussian indices"),
    ("completion_link_b", np.array([4], np.int32), r"completion_link_b is not \(1,\) Gaussian indices"),
])
def test_stored_completion_indices_outside_the_scene_are_one_line_errors(tmp_path, name, value, message):
    path = tmp_path / "m.npz"
    _model().save(path)
    np.savez(path, **{**dict(np.load(path)), name: value})
    with pytest.raises(PairGSError, match=f"m.npz: model field {message}"):
        SegmentationModel.load(path)


@pytest.mark.parametrize("damage, reason", [
    ("truncate", "not a readable .npz file (BadZipFile"),  # an interrupted copy
    ("flip", "Bad CRC-32 for file 'model_meta.npy'"),  # one flipped bit inside a stored array
    ("garbage", "not a readable .npz file (BadZipFile"),
    ("empty", "not a readable .npz file (BadZipFile"),
    ("other npz", "not a model file (KeyError)"),
])
def test_any_unreadable_file_is_one_pairgs_error_saying_why(tmp_path, damage, reason):
    path = tmp_path / "m.npz"
    _model().save(path)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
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
    assert reason in str(caught.value) and "pickle" not in str(caught.value)


def test_two_scenes_share_a_cache_folder(copy_toy_scene, tmp_path):
    first, second = copy_toy_scene("first"), copy_toy_scene("second")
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


class _Reads:
    """Counts the files file_hashes reads."""

    def __init__(self, monkeypatch):
        self.paths = []
        real = cache._file_sha256
        monkeypatch.setattr(cache, "_file_sha256", lambda path: self.paths.append(os.path.basename(path)) or real(path))


def _next_tick(path):
    """Return once a file written now gets a later ctime than ``path``'s (timestamps advance in
    ticks, so a write right after another may carry the same one)."""
    probe = path.with_name(path.name + ".probe")
    while True:
        probe.write_bytes(b"")
        if os.stat(probe).st_ctime_ns > os.stat(path).st_ctime_ns:
            return


def _sha256s(hashes):
    return [entry["sha256"] for entry in hashes.values()]


def test_kept_hashes_spare_reading_unchanged_files(tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "RACY_S", 0.0)  # files written by the test are not older than that
    a, b = tmp_path / "a.ply", tmp_path / "b.json"
    a.write_bytes(b"x" * 1000)
    b.write_text("{}")
    reads = _Reads(monkeypatch)
    first = file_hashes([str(a), str(b)])
    assert list(first) == [str(a), str(b)] and reads.paths == ["a.ply", "b.json"]
    again = file_hashes([str(a), str(b)], first)
    assert again == first and len(reads.paths) == 2  # nothing read again
    _next_tick(b)
    b.write_text("[]")  # same size, new content
    changed = file_hashes([str(a), str(b)], again)
    assert reads.paths[2:] == ["b.json"] and _sha256s(changed)[0] == _sha256s(first)[0] != _sha256s(changed)[1]
    assert cache.cache_key(PairGSParams(), changed) != cache.cache_key(PairGSParams(), first)


def test_an_edit_that_restores_size_and_mtime_is_still_caught(tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "RACY_S", 0.0)
    a = tmp_path / "a.ply"
    a.write_bytes(b"x" * 1000)
    before = file_hashes([str(a)])
    stat = os.stat(a)
    _next_tick(a)
    with open(a, "r+b") as handle:  # in place: the same inode and size
        handle.seek(500)
        handle.write(b"y")
    os.utime(a, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert (os.stat(a).st_mtime_ns, os.stat(a).st_size, os.stat(a).st_ino) == (stat.st_mtime_ns, 1000, stat.st_ino)
    assert _sha256s(file_hashes([str(a)], before)) != _sha256s(before)  # the ctime moved


def test_a_file_changed_just_before_its_hash_is_hashed_again(tmp_path, monkeypatch):
    # A write in the tick of the hash could leave its stat as it was.
    a = tmp_path / "a.ply"
    a.write_bytes(b"x" * 1000)
    reads = _Reads(monkeypatch)
    file_hashes([str(a)], file_hashes([str(a)]))
    assert reads.paths == ["a.ply", "a.ply"]


@pytest.mark.parametrize("damage", [[1], {"a": 3}, {"a": {"stat": "x"}}, {"a": {"sha256": 5}},
                                    {"a": {"hashed_ns": "0"}}])
def test_damaged_kept_hashes_are_hashed_anew(tmp_path, monkeypatch, damage):
    monkeypatch.setattr(cache, "RACY_S", 0.0)
    a = tmp_path / "a.ply"
    a.write_bytes(b"x" * 1000)
    good = file_hashes([str(a)])
    if isinstance(damage, dict):  # a wrong hash that only a damaged entry's trust would return
        damage = {str(a): value if not isinstance(value, dict) else {**good[str(a)], "sha256": "0" * 64, **value}
                  for value in damage.values()}
    assert _sha256s(file_hashes([str(a)], damage)) == _sha256s(good)
