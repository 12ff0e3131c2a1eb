import numpy as np
import pytest

from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.node_scores import absent_check, centred_features, part_scores, score_nodes


def test_scores_and_relevancy():
    features = np.eye(3, dtype=np.float32)
    valid = np.array([True, True, False])
    text = np.array([1.0, 0.0, 0.0])
    assert score_nodes(features, valid, text).tolist() == [1.0, 0.0, -np.inf]
    negatives = np.array([[0.0, 1.0, 0.0]])
    rel = score_nodes(features, valid, text, negatives)
    assert rel[0] == pytest.approx(1 / (1 + np.exp(-10))) and rel[1] == pytest.approx(1 / (1 + np.exp(10)))


def _chain_tree():
    # 0: a table {0..3}; 1: a mug {4..7}, copied down the levels as 2 and 3; 4: has no feature
    return ClusterTree(10, parent=[-1, -1, 1, 2, -1], level=[1, 1, 2, 3, 1], threshold=[0.5, 0.5, 0.6, 0.7, 0.5],
                       member_start=[0, 4, 8, 12, 16, 18],
                       member_index=[0, 1, 2, 3, 4, 5, 6, 7, 4, 5, 6, 7, 4, 5, 6, 7, 8, 9])


def test_centred_features_remove_the_scene_mean_with_an_object_copied_down_the_levels_counted_once():
    table, mug = np.array([1.0, 0.0, 0.0], np.float32), np.array([0.0, 1.0, 0.0], np.float32)
    features = np.stack([table, mug, mug, mug, np.zeros(3, np.float32)])
    valid = np.array([True, True, True, True, False])
    out, mean = centred_features(features, valid, _chain_tree())
    # table and mug weigh the same (the mug's three nodes share its members), not 1 : 3
    np.testing.assert_allclose(mean, [0.5, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(out[valid], axis=1), 1.0, atol=1e-6)
    assert not out[~valid].any()
    assert out[0] @ table > 0.7 and out[1] @ table < -0.7


def test_centred_features_keep_a_given_mean_and_leave_a_lone_node_as_it_is():
    features = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    tree = ClusterTree(2, parent=[-1, -1], level=[1, 1], threshold=[0.5, 0.5], member_start=[0, 1, 2],
                       member_index=[0, 1])
    out, mean = centred_features(features, np.array([True, True]), tree, mean=np.array([1.0, 0.0], np.float32))
    np.testing.assert_allclose(mean, [1.0, 0.0])
    np.testing.assert_allclose(out, [[0.0, 0.0], [-0.5 ** 0.5, 0.5 ** 0.5]], atol=1e-6)  # the first node is all mean
    lone, none = centred_features(features, np.array([False, True]), tree)
    assert none is None and np.array_equal(lone, [[0.0, 0.0], [0.0, 1.0]])


def test_absent_check_names_the_rule_and_its_value():
    feature, text = np.array([0.1, 0.995], np.float32), np.array([1.0, 0.0], np.float32)
    value, reason = absent_check(feature, text, np.zeros((1, 2)), ("cosine", 0.2))
    assert value == pytest.approx(0.1) and reason == "no match: cosine 0.100 of the best node < 0.2"
    assert absent_check(feature, text, np.zeros((1, 2)), ("cosine", 0.05))[1] is None
    with pytest.raises(Exception, match="unknown absent rule 'dot'"):
        absent_check(feature, text, np.zeros((1, 2)), ("dot", 0.2))


def test_part_scores_read_the_nodes_below_the_object_against_its_own_feature():
    # 0 {0..3} with 1 {0, 1} and its child 2 {0}, and 3 {2, 3} without a feature; 4 another root
    tree = ClusterTree(6, parent=[-1, 0, 1, 0, -1], level=[1, 2, 3, 2, 1], threshold=[0.5, 0.6, 0.7, 0.6, 0.5],
                       member_start=[0, 4, 6, 7, 9, 11], member_index=[0, 1, 2, 3, 0, 1, 0, 2, 3, 4, 5])
    whole = np.array([1.0, 0.0, 0.0], np.float32)
    features = np.stack([whole, whole + [0, 1, 0], whole + [0, 0, 2], whole + [0, 1, 0], [0, 1, 0]]).astype(np.float32)
    valid = np.array([True, True, True, False, True])
    scores = part_scores(features, valid, tree, 0, np.array([1.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    # the child leans the phrase's way beyond the object, the grandchild across it; the object
    # itself, the node without a feature and the other root score -inf
    assert scores[1] == pytest.approx(1.0) and scores[2] == pytest.approx(0.0)
    assert np.isneginf(scores[[0, 3, 4]]).all()
