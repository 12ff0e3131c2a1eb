import numpy as np
import pytest
from tree_reference import reference_tree, tree_as_triples

from pairgs_ros.errors import PairGSError
from pairgs_ros.tree import (
    dbscan_level,
    hdbscan_tree,
    single_level_dbscan,
    tree_dbscan,
)

THETAS = [0.6, 0.7, 0.8, 0.9]


class Graph:
    """A directed graph with exactly k out-edges per node, built clique by clique."""

    def __init__(self, k):
        self.k, self.src, self.dst, self.w, self.n = k, [], [], [], 0

    def clique(self, size, weight):
        nodes = list(range(self.n, self.n + size))
        self.n += size
        for i in nodes:
            others = [j for j in nodes if j != i][: self.k]
            for j in others:
                self.add(i, j, weight)
        return nodes

    def add(self, i, j, w):
        self.src.append(i)
        self.dst.append(j)
        self.w.append(w)

    def rewire(self, i, old, new, w):
        for e, (a, b) in enumerate(zip(self.src, self.dst)):
            if (a, b) == (i, old):
                self.dst[e], self.w[e] = new, w
                return
        raise KeyError((i, old))

    def arrays(self):
        return np.array(self.src), np.array(self.dst), np.array(self.w, float), self.n


def _sets(tree, level=None):
    return sorted(tuple(tree.members(i)) for i in range(len(tree)) if level is None or tree.level[i] == level)


def test_two_cliques_split_at_the_right_level():
    g = Graph(k=4)
    a = g.clique(8, 0.95)
    b = g.clique(8, 0.95)
    for i in range(3):  # weak links between the cliques
        g.rewire(a[i], a[i + 1], b[i], 0.75)
        g.rewire(b[i], b[i + 1], a[i], 0.75)
    tree = tree_dbscan(*g.arrays(), k=4, thresholds=THETAS, rho_min=0.5)
    roots = tree.roots()
    assert len(roots) == 1 and tree.size(roots[0]) == 16 and tree.level[roots[0]] == 1
    children = tree.children(roots[0])
    assert len(children) == 2
    assert all(tree.level[c] == 3 and tree.threshold[c] == 0.8 for c in children)  # first θ above 0.75
    groups = [set(tree.members(c)) for c in children]
    assert all(grp <= set(a) or grp <= set(b) for grp in groups)
    assert sum(len(grp) for grp in groups) >= 8  # erosion >= 0.5


def test_fewer_than_two_children_carry_the_parent_unchanged():
    g = Graph(k=4)
    a = g.clique(8, 0.95)
    b = g.clique(8, 0.85)
    g.rewire(a[0], a[1], b[0], 0.99)
    g.rewire(b[0], b[1], a[0], 0.99)
    tree = tree_dbscan(*g.arrays(), k=4, thresholds=THETAS, rho_min=0.5)
    # Up to 0.8 all nodes stay one cluster (no new nodes); at 0.9 clique b dissolves into noise
    # (one child: still carried, no node); nothing else is added.
    assert len(tree) == 1 and tree.level[0] == 1


def test_low_erosion_split_is_dropped_and_not_carried():
    g = Graph(k=4)
    a = g.clique(6, 0.95)
    b = g.clique(6, 0.95)
    c = g.clique(20, 0.65)  # dissolves at 0.7, leaving a and b: 12 of 32 < 0.5
    g.rewire(a[0], a[1], c[0], 0.99)
    g.rewire(b[0], b[1], c[1], 0.99)
    g.rewire(c[0], c[1], a[0], 0.99)
    g.rewire(c[1], c[2], b[0], 0.99)
    src, dst, w, n = g.arrays()
    tree = tree_dbscan(src, dst, w, n, k=4, thresholds=THETAS, rho_min=0.5)
    # At 0.7 the split gives a + c[0] and b + c[1]: 14 of 32 < 0.5, so the root stays a leaf,
    # even though a and b alone would split further at higher thresholds.
    assert len(tree) == 1 and tree.size(0) == 32
    # With a lenient erosion the same split is kept.
    lenient = tree_dbscan(src, dst, w, n, k=4, thresholds=THETAS, rho_min=0.2)
    assert sorted(lenient.size(c) for c in lenient.children(0)) == [7, 7]


def test_a_carried_parent_keeps_its_noise_members():
    # Level 1 (0.6): one cluster of 26. Level 2 (0.7): the 10 fringe nodes turn noise and a ∪ b
    # is the only child, so the parent is carried on, fringe included. Level 3 (0.8): a and b
    # split, covering 16 of the carried 26 (0.62): below rho_min 0.7 the split is dropped. A parent
    # that shed its noise when carried would see 16 of 16 and keep it.
    g = Graph(k=4)
    a = g.clique(8, 0.95)
    b = g.clique(8, 0.95)
    for i in range(3):
        g.rewire(a[i], a[i + 1], b[i], 0.75)
        g.rewire(b[i], b[i + 1], a[i], 0.75)
    fringe = list(range(g.n, g.n + 10))
    g.n += 10
    for f in fringe:  # core at 0.6 only; nothing core points to them
        for j in a[:4]:
            g.add(f, j, 0.65)
    src, dst, w, n = g.arrays()
    strict = tree_dbscan(src, dst, w, n, k=4, thresholds=THETAS, rho_min=0.7)
    assert len(strict) == 1 and strict.size(0) == 26
    lenient = tree_dbscan(src, dst, w, n, k=4, thresholds=THETAS, rho_min=0.6)
    assert sorted(map(tuple, (lenient.members(c) for c in lenient.children(0)))) == [tuple(a), tuple(b)]
    assert tree_as_triples(strict) == reference_tree(src, dst, w, n, 4, THETAS, 0.7)


def test_boundary_node_is_not_core_but_joins():
    g = Graph(k=3)
    a = g.clique(6, 0.95)
    g.n += 1  # node 6: its own out-edges are weak, but core nodes point to it strongly
    boundary = 6
    for j in a[:3]:
        g.add(boundary, j, 0.3)
    g.rewire(a[0], a[1], boundary, 0.9)
    src, dst, w, n = g.arrays()
    result = dbscan_level(src, dst, w, np.bincount(src, minlength=n), np.zeros(n, np.int64), 3, 0.6)
    assert not result.core[boundary] and result.core[a[1]]
    assert result.labels[boundary] == result.labels[a[0]] >= 0


def test_isolated_noise_and_single_level():
    g = Graph(k=3)
    a = g.clique(6, 0.95)
    lonely = g.clique(4, 0.1)
    tree = single_level_dbscan(*g.arrays(), k=3, theta=0.6)
    assert _sets(tree) == [tuple(a)]
    assert tree.labels()[lonely].tolist() == [-1] * 4


def test_random_knn_graph_invariants():
    rng = np.random.default_rng(0)
    n, k = 400, 6
    labels = rng.integers(0, 4, n)
    src = np.repeat(np.arange(n), k)
    dst = np.array([rng.choice(np.nonzero(labels == labels[i])[0], k) for i in range(n)]).ravel()
    w = np.where(rng.uniform(size=n * k) < 0.9, rng.uniform(0.8, 1.0, n * k), rng.uniform(0, 1, n * k))
    tree = tree_dbscan(src, dst, w, n, k=k)
    for node in range(len(tree)):
        members = tree.members(node)
        assert np.all(np.diff(members) > 0)
        parent = tree.parent[node]
        if parent >= 0:
            assert set(members) <= set(tree.members(parent)) and tree.level[node] > tree.level[parent]
    for level in set(tree.level.tolist()):  # nodes created at one level are disjoint
        sets = [set(tree.members(i)) for i in np.nonzero(tree.level == level)[0]]
        assert sum(map(len, sets)) == len(set().union(*sets))


def test_hdbscan_ablation_builds_a_tree():
    g = Graph(k=5)
    for _ in range(3):
        g.clique(30, 0.95)
    src, dst, w, n = g.arrays()
    tree = hdbscan_tree(src, dst, w, n, min_cluster_size=10, min_samples=5)
    clusters = {tuple(tree.members(i)) for i in range(len(tree))}
    assert {tuple(range(0, 30)), tuple(range(30, 60)), tuple(range(60, 90))} <= clusters


@pytest.mark.parametrize("kwargs, message", [
    ({"thresholds": [0.9, 0.6]}, "increasing"),
    ({"k": 0}, "k must be"),
    ({"rho_min": 2.0}, "rho_min"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises(PairGSError, match=message):
        tree_dbscan([0], [1], [0.5], 2, **kwargs)


def test_bad_edges():
    with pytest.raises(PairGSError, match="endpoints"):
        tree_dbscan([0], [5], [0.5], 2)
    with pytest.raises(PairGSError, match="one length"):
        tree_dbscan([0, 1], [1], [0.5], 2)


def _planted_digraph(seed, n=160, k=4):
    """Out-degree k digraph over three communities of two sub-communities each: strong edges
    inside a sub-community, medium inside a community, weak across, a few random ones, and a
    fringe of nodes whose out-edges are all weak (noise from the second level on)."""
    rng = np.random.default_rng(seed)
    sub = rng.integers(0, 6, n)
    top = sub // 2
    fringe = rng.uniform(size=n) < 0.15
    src, dst, weight = [], [], []
    for i in range(n):
        for _ in range(k):
            if fringe[i]:
                src.append(i)
                dst.append(int(rng.choice(np.flatnonzero((sub == sub[i]) & ~fringe))))
                weight.append(round(rng.uniform(0.6, 0.68), 3))
                continue
            draw = rng.uniform()
            pool = (sub == sub[i]) if draw < 0.7 else (top == top[i]) if draw < 0.9 else np.ones(n, bool)
            pool[i] = False
            j = int(rng.choice(np.flatnonzero(pool)))
            w = rng.uniform(0.85, 1.0) if sub[j] == sub[i] else rng.uniform(0.6, 0.92) if top[j] == top[i] \
                else rng.uniform(0.3, 0.8)
            src.append(i)
            dst.append(j)
            weight.append(round(w, 3))  # ties between border candidates happen
    return np.array(src), np.array(dst), np.array(weight), n


@pytest.mark.parametrize("seed", range(40))
def test_tree_dbscan_equals_the_per_parent_reference(seed):
    # Each rule of Algorithm 1 changes this tree when broken: an out-edge leaving the parent must
    # stop a node from being core, a border node joins its strongest core neighbour, a carried
    # parent keeps its noise members for the next level.
    src, dst, weight, n = _planted_digraph(seed)
    thresholds = np.linspace(0.6, 0.99, 10)
    rho_min = (0.5, 0.3, 0.7, 0.0)[seed % 4]
    tree = tree_dbscan(src, dst, weight, n, k=4, thresholds=thresholds, rho_min=rho_min)
    expected = reference_tree(src, dst, weight, n, 4, thresholds, rho_min)
    assert len(expected) >= 3, "the graph should make a tree with some depth"
    assert tree_as_triples(tree) == expected


@pytest.mark.parametrize("seed", range(12))
def test_part_levels_equal_the_reference(seed):
    # Part evidence: an edge across sub-communities keeps its affinity at the object level but
    # loses it at the part level; the last levels split on the smaller of the two.
    src, dst, weight, n = _planted_digraph(seed)
    rng = np.random.default_rng(1000 + seed)
    part = np.round(np.where(rng.uniform(size=len(weight)) < 0.3, weight * rng.uniform(0.2, 0.9, len(weight)),
                             weight), 3)
    thresholds = np.linspace(0.6, 0.99, 10)
    for part_levels in (1, 4, 10):
        tree = tree_dbscan(src, dst, weight, n, k=4, thresholds=thresholds, part_weight=part, part_levels=part_levels)
        assert tree_as_triples(tree) == reference_tree(src, dst, weight, n, 4, thresholds, 0.5, part, part_levels)
    plain = tree_dbscan(src, dst, weight, n, k=4, thresholds=thresholds)
    assert tree_as_triples(tree_dbscan(src, dst, weight, n, k=4, thresholds=thresholds, part_weight=part,
                                       part_levels=0)) == tree_as_triples(plain)


def test_part_levels_need_a_part_weight_in_range():
    with pytest.raises(PairGSError, match="part_levels needs a part_weight"):
        tree_dbscan([0], [1], [0.5], 2, part_levels=2)
    with pytest.raises(PairGSError, match="part_levels must lie in 0..10"):
        tree_dbscan([0], [1], [0.5], 2, part_weight=[0.5], part_levels=11)


def test_the_tree_tests_catch_the_three_rule_mutations():
    import subprocess
    import sys

    from conftest import ROOT

    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "check-tree-mutations")], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("caught:") == 3
