import numpy as np
import pytest

from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.errors import PairGSError


def _tree():
    """Two roots over 6 points: {0..3} with children {0, 1} and {2}; {4}; point 5 in none."""
    return ClusterTree(6, parent=[-1, -1, 0, 0], level=[1, 1, 2, 2], threshold=[0.6, 0.6, 0.8, 0.8],
                       member_start=[0, 4, 5, 7, 8], member_index=[0, 1, 2, 3, 4, 0, 1, 2],
                       thresholds=[0.6, 0.8])


def test_navigation():
    tree = _tree()
    assert len(tree) == 4 and tree.roots().tolist() == [0, 1] and tree.children(0).tolist() == [2, 3]
    assert tree.members(2).tolist() == [0, 1] and tree.size(0) == 4 and tree.size().tolist() == [4, 1, 2, 1]
    assert tree.ancestors(3) == [0] and tree.ancestors(1) == []
    assert tree.descendants(0).tolist() == [False, False, True, True] and not tree.descendants(2).any()
    deep = ClusterTree(3, parent=[-1, 0, 1, -1], level=[1, 1, 2, 1], threshold=[0.6] * 4,  # levels need not rise
                       member_start=[0, 3, 5, 6, 7], member_index=[0, 1, 2, 0, 1, 0, 2])
    assert deep.descendants(0).tolist() == [False, True, True, False]
    assert tree.nested(0, 3) and tree.nested(2, 0) and not tree.nested(2, 3) and not tree.nested(1, 2)
    assert tree.labels().tolist() == [2, 2, 3, 0, 1, -1]
    assert tree.labels(level=1).tolist() == [0, 0, 0, 0, 1, -1]
    assert tree.union([3, 1, 2]).tolist() == [0, 1, 2, 4] and tree.union([]).tolist() == []
    assert tree.union([0, 2]).dtype == np.int64


def test_save_load_round_trip(tmp_path):
    tree = _tree()
    tree.save(tmp_path / "t.npz")
    again = ClusterTree.load(tmp_path / "t.npz")
    assert again.n_points == 6
    for name in ("parent", "level", "threshold", "member_start", "member_index", "thresholds"):
        np.testing.assert_array_equal(getattr(again, name), getattr(tree, name))
    prefixed = ClusterTree.from_arrays(tree.to_arrays("tree_"), "tree_")
    assert prefixed.members(2).tolist() == [0, 1]


def test_unreadable_files_name_the_file(tmp_path):
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(PairGSError, match="bad.npz"):
        ClusterTree.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", meta=np.array('{"format": "something else"}'))
    with pytest.raises(PairGSError, match="other.npz: .*not a cluster tree of format"):
        ClusterTree.load(tmp_path / "other.npz")
    arrays = _tree().to_arrays()
    del arrays["level"]
    with pytest.raises(PairGSError, match="not a cluster tree \\(KeyError"):
        ClusterTree.from_arrays(arrays)


@pytest.mark.parametrize("change, message", [
    ({"level": [1, 1, 2]}, "inconsistent lengths"),
    ({"member_start": [0, 4, 5, 7, 9]}, "member offsets"),
    ({"member_start": [0, 5, 4, 7, 8]}, "member offsets"),
    ({"parent": [-1, -1, 3, 0]}, "parents must precede"),
])
def test_inconsistent_arrays_are_refused(change, message):
    fields = dict(parent=[-1, -1, 0, 0], level=[1, 1, 2, 2], threshold=[0.6, 0.6, 0.8, 0.8],
                  member_start=[0, 4, 5, 7, 8], member_index=[0, 1, 2, 3, 4, 0, 1, 2])
    with pytest.raises(PairGSError, match=message):
        ClusterTree(6, **{**fields, **change})
