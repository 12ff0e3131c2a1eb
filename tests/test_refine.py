import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.refine import refine
from pairgs_ros.cluster_tree import ClusterTree


def _reference(tree, m_iv, weight, id_maps, masks, tables, opacity, tau, view_check):
    """docs/method.md's SR formulas node by node, view by view, Gaussian by Gaussian."""
    out = []
    for node in range(len(tree)):
        members = set(tree.members(node).tolist())
        majors, weights = [], []
        for v in range(m_iv.shape[1]):
            votes = [m_iv[i, v] for i in members if m_iv[i, v] >= 0]
            if not votes:
                majors.append(-1), weights.append(0.0)
                continue
            values, counts = np.unique(votes, return_counts=True)
            major = values[np.argmax(counts)]  # ties: the lower mask id
            mask = masks[v] == major
            matched = sum(weight[i, v] for i in members if m_iv[i, v] == major)
            if view_check == "id-map":
                cluster = np.isin(id_maps[v], list(members))
                iou = (cluster & mask).sum() / (cluster | mask).sum()
            else:
                labelled = sum(weight[i, v] for i in members if m_iv[i, v] >= 0)
                iou = matched / (labelled + weight[m_iv[:, v] == major, v].sum() - matched)
            w = matched * mask.sum() if iou >= tau else 0.0
            majors.append(major), weights.append(w)
        total, alpha = np.zeros(tables[0].shape[1]), 0.0
        for i in members:
            views = [v for v in range(m_iv.shape[1]) if weights[v] > 0 and m_iv[i, v] == majors[v]]
            s = sum(weights[v] for v in views)
            if s == 0:
                continue
            f_i = sum(weights[v] * tables[v][majors[v]] for v in views) / s
            total += opacity[i] * f_i
            alpha += opacity[i]
        out.append(total / alpha if alpha > 0 else total)
    return np.array(out)


@pytest.mark.parametrize("view_check, tau", [("id-map", 0.5), ("contribution", 0.5), ("contribution", 0.7)])
def test_refine_matches_the_formulas(view_check, tau):
    rng = np.random.default_rng(0)
    n, n_views, h, w, dim = 40, 5, 6, 8, 7
    labels = rng.integers(0, 3, n)  # three "objects"
    masks, id_maps, tables = [], [], []
    m_iv = np.full((n, n_views), -2, np.int16)
    for v in range(n_views):
        id_map = rng.integers(-1, n, (h, w))
        mask = np.where(id_map >= 0, labels[np.maximum(id_map, 0)], -1)
        flip = rng.uniform(size=mask.shape) < 0.1
        mask = np.where(flip, rng.integers(-1, 3, mask.shape), mask)
        masks.append(mask), id_maps.append(id_map), tables.append(rng.normal(size=(3, dim)).astype(np.float32))
        m_iv[:, v] = np.where(rng.uniform(size=n) < 0.8, labels, rng.choice([-1, -2, 0, 1, 2], n))
    weight = rng.uniform(0.01, 1, (n, n_views)).astype(np.float32)
    opacity = rng.uniform(0.1, 1, n)
    members = [np.nonzero(labels == c)[0] for c in range(3)]
    top = np.sort(np.concatenate(members[:2]))
    tree = ClusterTree(n, parent=[-1, -1, 0, 0], level=[1, 1, 2, 2], threshold=[0.6, 0.6, 0.7, 0.7],
                       member_start=np.cumsum([0, len(top), len(members[2]), len(members[0]), len(members[1])]),
                       member_index=np.concatenate([top, members[2], members[0], members[1]]))
    result = refine(tree, m_iv, weight, id_maps, masks, lambda v: tables[v], opacity, tau=tau, view_check=view_check,
                    progress=False)
    expected = _reference(tree, m_iv, weight, id_maps, masks, tables, opacity, tau, view_check)
    assert 0 < result.views_kept.sum() < len(tree) * n_views  # the check keeps some views and drops others
    for node in range(4):
        norm = np.linalg.norm(expected[node])
        assert result.valid[node] == (norm > 0)
        if norm > 0:
            np.testing.assert_allclose(result.features[node], expected[node] / norm, atol=1e-5)
    assert result.views_kept.max() <= n_views


def test_refine_drops_views_below_the_iou_threshold():
    # Node 0 = Gaussians {0, 1}: its pixels never overlap its majority mask 0 (the pixel check
    # drops the view), yet they are all the Gaussians labelled 0 (the contribution check keeps it).
    # Node 1 = Gaussian {2}: it holds every pixel of mask 0, but carries a tenth of the
    # contribution of the Gaussians labelled 0 (the contribution check drops the view).
    tree = ClusterTree(4, parent=[-1, -1], level=[1, 1], threshold=[0.6, 0.6], member_start=[0, 2, 3],
                       member_index=[0, 1, 2])
    id_maps = [np.array([[0, 1], [2, 2]])]
    masks = [np.array([[-1, -1], [0, 0]])]
    m_iv = np.array([[0], [0], [0], [-1]], np.int16)
    weight = np.array([[1.0], [1.0], [0.2], [5.0]], np.float32)
    kept = {check: refine(tree, m_iv, weight, id_maps, masks, lambda v: np.eye(1, 3), np.ones(4), view_check=check,
                          progress=False) for check in ("id-map", "contribution")}
    assert kept["id-map"].views_kept.tolist() == [0, 1] and kept["contribution"].views_kept.tolist() == [1, 0]
    for result in kept.values():
        dropped = result.views_kept == 0
        assert not result.valid[dropped].any() and not result.features[dropped].any()


def test_refine_bad_input():
    tree = ClusterTree(2, parent=[-1], level=[1], threshold=[0.6], member_start=[0, 2], member_index=[0, 1])
    with pytest.raises(PairGSError, match="disagree"):
        refine(tree, np.zeros((2, 2), np.int16), np.ones((2, 1)), [], [], lambda v: None, np.ones(2))
    with pytest.raises(PairGSError, match="view check must be one of contribution, id-map, got 'iou'"):
        refine(tree, np.zeros((2, 1), np.int16), np.ones((2, 1)), [np.zeros((1, 1))], [np.zeros((1, 1))],
               lambda v: np.eye(1), np.ones(2), view_check="iou")
    with pytest.raises(PairGSError, match="tau"):
        refine(tree, np.zeros((2, 1), np.int16), np.ones((2, 1)), [np.zeros((1, 1))], [np.zeros((1, 1))],
               lambda v: np.eye(1), np.ones(2), tau=0)
