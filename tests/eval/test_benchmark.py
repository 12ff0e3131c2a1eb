import numpy as np
import pytest

from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.errors import PairGSError
from pairgs_ros.eval.benchmark import load_benchmark, tree_oracle


def test_tree_oracle_is_each_nodes_3d_iou_without_the_noise():
    # 8 Gaussians, the truth 0..2, Gaussian 7 boundary noise; nodes: {0, 1, 2, 3, 7}, its child
    # {0, 1, 2}, {} and {4, 5}.
    members = [[0, 1, 2, 3, 7], [0, 1, 2], [], [4, 5]]
    sizes = [len(m) for m in members]
    tree = ClusterTree(8, parent=np.array([-1, 0, -1, -1]), level=np.array([1, 2, 1, 1]), threshold=np.zeros(4),
                       member_start=np.concatenate([[0], np.cumsum(sizes)]),
                       member_index=np.array([i for m in members for i in m], np.int64))
    truth = np.zeros(8, bool)
    truth[:3] = True
    valid = np.ones(8, bool)
    valid[7] = False
    np.testing.assert_allclose(tree_oracle(tree, truth, valid), [3 / 4, 1.0, 0.0, 0.0])


def test_scenes_without_ground_truth_are_refused(tmp_path):
    with pytest.raises(PairGSError, match="no gt/ folder"):
        load_benchmark(tmp_path)


def test_a_label_file_for_another_scene_is_refused(ci_scene, tmp_path):
    import shutil

    copy = tmp_path / "scene"
    shutil.copytree(ci_scene, copy)
    with np.load(copy / "gt" / "gaussians.npz") as labels:
        arrays = {name: labels[name][:-1] for name in labels.files}
    np.savez_compressed(copy / "gt" / "gaussians.npz", **arrays)
    with pytest.raises(PairGSError, match="labels .* Gaussians, the PLY has"):
        load_benchmark(copy)
