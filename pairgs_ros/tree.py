"""TreeDBSCAN (PairGS stage HC, paper Alg. 1): the :class:`~.cluster_tree.ClusterTree` of an affinity graph.

DBSCAN on a directed affinity graph, re-run inside every surviving cluster at rising thresholds,
so that one tree holds objects and their parts. The rules are those of docs/method.md (HC):

- a node is **core** at threshold θ when all of its out-edges (at least ``k``) stay inside its
  current cluster and have e ≥ θ;
- clusters are the weakly connected components of core nodes over core→core edges with e ≥ θ;
  a non-core node joins the cluster of the core node with the strongest edge to it (e ≥ θ);
  everything else is noise at that level;
- level 1 runs on the whole graph; at level l > 1 every surviving cluster is split on its own
  subgraph: fewer than two children carry it on unchanged, children covering less than
  ``rho_min`` of it drop the split (the cluster stops there), otherwise the children join the
  tree under it.

Every level is one pass over the edges of all clusters at once, and edges that can no longer
matter are dropped before the next level. The pass is a union-find written in numba rather than
scipy.sparse.csgraph.connected_components: that needs a CSR matrix and its transpose built anew
at every level, which alone costs more than the whole union-find over the same edge list.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence

import numba
import numpy as np
from scipy.sparse.csgraph import connected_components

from .cluster_tree import ClusterTree
from .errors import PairGSError


def _check_edges(src, dst, weight, n_nodes):
    src, dst = np.asarray(src, np.int64), np.asarray(dst, np.int64)
    weight = np.asarray(weight, np.float64)
    if not (src.shape == dst.shape == weight.shape) or src.ndim != 1:
        raise PairGSError(f"src, dst and weight must be (E,) arrays of one length, got "
                          f"{src.shape}, {dst.shape}, {weight.shape}")
    if len(src) and (min(src.min(), dst.min()) < 0 or max(src.max(), dst.max()) >= n_nodes):
        raise PairGSError(f"edge endpoints must lie in 0..{n_nodes - 1}")
    if np.isnan(weight).any():
        raise PairGSError("edge weights contain NaN")
    return src, dst, weight


@dataclass(frozen=True)
class LevelResult:
    """One DBSCAN pass over all groups: ``labels`` (n,) component per node (−1 noise),
    ``component_group`` (C,) the group each component lies in, ``core`` (n,) bool."""

    labels: np.ndarray
    component_group: np.ndarray
    core: np.ndarray


@numba.njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@numba.njit(cache=True)
def _cluster_kernel(src, dst, weight, core, theta, labels):
    """Components of core nodes over core→core edges ≥ θ (union-find), then each non-core node
    reached by an edge ≥ θ from a core node joins the cluster of its strongest such edge (ties:
    the lower source). Returns the number of components; ``labels`` (n,) gets −1 for noise."""
    n = core.shape[0]
    parent = np.arange(n).astype(np.int32)
    for e in range(src.shape[0]):
        i, j = src[e], dst[e]
        if weight[e] >= theta and core[i] and core[j]:
            a, b = _find(parent, i), _find(parent, j)
            if a != b:
                parent[max(a, b)] = min(a, b)
    n_components = 0
    component_of_root = np.full(n, -1, np.int32)
    for i in range(n):  # ids in order of each component's lowest node: deterministic
        labels[i] = -1
        if core[i]:
            root = _find(parent, i)
            if component_of_root[root] < 0:
                component_of_root[root] = n_components
                n_components += 1
            labels[i] = component_of_root[root]
    best_w = np.full(n, -1.0, weight.dtype)
    best_src = np.full(n, -1, np.int32)
    for e in range(src.shape[0]):
        i, j = src[e], dst[e]
        if weight[e] >= theta and core[i] and not core[j]:
            if weight[e] > best_w[j] or (weight[e] == best_w[j] and i < best_src[j]):
                best_w[j] = weight[e]
                best_src[j] = i
    for j in range(n):
        if best_src[j] >= 0:
            labels[j] = labels[best_src[j]]
    return n_components


@numba.njit(cache=True)
def _shrink_edges(src, dst, group, lost, weakest, theta):
    """Mark sources of edges that left their cluster (and nodes weaker than θ) as lost; (E,) bool
    of the edges to keep: inside a cluster, from a source that may still be core."""
    for e in range(src.shape[0]):
        if group[src[e]] < 0 or group[src[e]] != group[dst[e]]:
            lost[src[e]] = True
    for i in range(lost.shape[0]):
        if weakest[i] < theta:
            lost[i] = True
    keep = np.zeros(src.shape[0], np.bool_)
    for e in range(src.shape[0]):
        keep[e] = not lost[src[e]] and group[src[e]] >= 0 and group[src[e]] == group[dst[e]]
    return keep


def _cluster_cores(src, dst, weight, core, group, theta) -> LevelResult:
    """Clusters of one DBSCAN pass over edges that all lie inside their group."""
    labels = np.empty(len(core), np.int32)
    n_components = _cluster_kernel(src, dst, weight, core, theta, labels)
    labels = labels.astype(np.int64)
    component_group = np.full(n_components, -1, np.int64)
    core_ids = np.nonzero(core)[0]
    component_group[labels[core_ids]] = group[core_ids]
    return LevelResult(labels=labels, component_group=component_group, core=core)


def dbscan_level(src, dst, weight, out_degree, group, k: int, theta: float) -> LevelResult:
    """Graph DBSCAN at threshold ``theta`` inside every group of ``group`` (n,) at once.

    ``group[i]`` is the cluster node i belongs to (−1: not taking part); only edges inside one
    group count. ``out_degree`` is each node's out-degree in the full graph, so that an edge
    leaving the group still makes its source non-core.
    """
    n = len(group)
    src, dst, weight = np.asarray(src), np.asarray(dst), np.asarray(weight, np.float64)
    inside = (group[src] >= 0) & (group[src] == group[dst])
    n_strong = np.bincount(src[inside & (weight >= theta)], minlength=n)
    core = (group >= 0) & (out_degree >= k) & (n_strong == out_degree)
    return _cluster_cores(src[inside], dst[inside], weight[inside], core, group, theta)


def _csr_members(labels: np.ndarray, n_labels: int):
    """Sorted members of each label 0..n_labels−1 as (start (n_labels+1,), index)."""
    points = np.nonzero(labels >= 0)[0]
    order = np.argsort(labels[points], kind="stable")
    index = points[order]
    start = np.zeros(n_labels + 1, np.int64)
    np.cumsum(np.bincount(labels[points], minlength=n_labels), out=start[1:])
    return start, index


def tree_dbscan(src, dst, weight, n_nodes: int, k: int = 10, thresholds: Sequence[float] = None,
                rho_min: float = 0.5, part_weight=None, part_levels: int = 0) -> ClusterTree:
    """Build the PairGS cluster tree of a directed affinity graph.

    Parameters
    ----------
    src, dst : (E,) int
        Directed edges i→j (PairGS: each node's k nearest neighbours in descriptor space).
    weight : (E,) float
        Affinity e_ij in [0, 1].
    n_nodes : int
    k : int
        min_samples: a core node needs at least k out-edges, all inside and ≥ θ.
    thresholds : (L,) increasing floats
        θ_1 < … < θ_L; default ``linspace(0.6, 0.99, 10)``.
    rho_min : float
        Minimum erosion Σ|child| / |parent| for a split to be kept.
    part_weight : (E,) float, optional
        A second affinity on the same edges (PairGS with part evidence: from the part-level
        masks). The last ``part_levels`` levels split on min(weight, part_weight): a relation
        must hold at both granularities there, so parts separate only once objects have.
    part_levels : int
        How many of the deepest levels use ``part_weight`` (0: none, the paper's TreeDBSCAN).
    """
    src, dst, weight = _check_edges(src, dst, weight, n_nodes)
    thresholds = np.linspace(0.6, 0.99, 10) if thresholds is None else np.asarray(thresholds, np.float64)
    if thresholds.ndim != 1 or len(thresholds) == 0 or np.any(np.diff(thresholds) <= 0):
        raise PairGSError("thresholds must be a non-empty increasing sequence")
    if k < 1:
        raise PairGSError(f"k must be >= 1, got {k}")
    if not 0 <= rho_min <= 1:
        raise PairGSError(f"rho_min must lie in [0, 1], got {rho_min}")
    if not 0 <= part_levels <= len(thresholds):
        raise PairGSError(f"part_levels must lie in 0..{len(thresholds)}, got {part_levels}")
    if part_levels:
        if part_weight is None:
            raise PairGSError("part_levels needs a part_weight")
        _, _, part_weight = _check_edges(src, dst, part_weight, n_nodes)
    out_degree = np.bincount(src, minlength=n_nodes)
    # A node is core at θ iff all its out-edges are inside its cluster and its weakest one is
    # ≥ θ. θ only rises and clusters only split, so a node that fails once never becomes core
    # again: its out-edges are dropped for good, and the edge set shrinks level by level.
    weakest = np.full(n_nodes, np.inf)
    np.minimum.at(weakest, src, weight)
    lost = out_degree < k  # too few out-edges, or one that left its cluster
    # 32-bit ids halve the memory traffic of the per-level passes (they are bound by it).
    src, dst = src.astype(np.int32), dst.astype(np.int32)

    parents: List[np.ndarray] = []
    levels: List[np.ndarray] = []
    node_thresholds: List[np.ndarray] = []
    starts: List[np.ndarray] = []
    indices: List[np.ndarray] = []
    n_total = 0

    group = np.zeros(n_nodes, np.int64)  # level 1: one group, the whole graph (not a tree node)
    first_part_level = len(thresholds) - part_levels + 1 if part_levels else len(thresholds) + 1
    for level, theta in enumerate(thresholds, start=1):
        if level == first_part_level:
            # The affinity only falls (min), so nodes already lost stay lost; only the weakest
            # out-edge of the others needs recomputing (all their out-edges are still here).
            weight = np.minimum(weight, part_weight)
            weakest = np.full(n_nodes, np.inf)
            np.minimum.at(weakest, src, weight)
        core = (group >= 0) & ~lost & (weakest >= theta)
        result = _cluster_cores(src, dst, weight, core, group.astype(np.int32), theta)
        labels, component_group = result.labels, result.component_group
        n_comp = len(component_group)
        if level == 1:
            split = np.ones(n_comp, bool)  # every level-1 cluster is a root
            parent_of_component = np.full(n_comp, -1, np.int64)
            new_group = np.full(n_nodes, -1, np.int64)
        else:
            n_groups = n_total
            children = np.bincount(component_group, minlength=n_groups)
            covered = np.bincount(component_group, weights=np.bincount(labels[labels >= 0], minlength=n_comp),
                                  minlength=n_groups)
            group_size = np.bincount(group[group >= 0], minlength=n_groups)
            with np.errstate(invalid="ignore", divide="ignore"):
                erosion = np.where(group_size > 0, covered / np.maximum(group_size, 1), 0.0)
            keep_split = (children >= 2) & (erosion >= rho_min)
            carried = children < 2
            split = keep_split[component_group]
            parent_of_component = component_group
            # Carried groups keep all their members (noise included) for the next level.
            new_group = np.where(group >= 0, np.where(carried[np.maximum(group, 0)], group, -1), -1)
        new_ids = np.full(n_comp, -1, np.int64)
        new_ids[split] = n_total + np.arange(int(split.sum()))
        if split.any():
            member_labels = np.where(labels >= 0, new_ids[np.maximum(labels, 0)], -1)
            member_labels = np.where(member_labels >= 0, member_labels - n_total, -1)
            start, index = _csr_members(member_labels, int(split.sum()))
            parents.append(parent_of_component[split])
            levels.append(np.full(int(split.sum()), level))
            node_thresholds.append(np.full(int(split.sum()), theta))
            starts.append(start[1:] + (sum(len(i) for i in indices)))
            indices.append(index)
            in_new = (labels >= 0) & (new_ids[np.maximum(labels, 0)] >= 0)
            new_group[in_new] = new_ids[labels[in_new]]
        n_total += int(split.sum())
        group = new_group
        if not (group >= 0).any():
            break
        # Edges from nodes that can no longer be core are never used again (borders and
        # connectivity both start at a core node).
        keep = _shrink_edges(src, dst, group.astype(np.int32), lost, weakest, theta)
        src, dst, weight = src[keep], dst[keep], weight[keep]
        if part_levels:
            part_weight = part_weight[keep]

    member_start = np.concatenate([[0]] + starts) if starts else np.zeros(1, np.int64)
    return ClusterTree(n_points=n_nodes,
                       parent=np.concatenate(parents) if parents else np.zeros(0, np.int64),
                       level=np.concatenate(levels) if levels else np.zeros(0, np.int64),
                       threshold=np.concatenate(node_thresholds) if node_thresholds else np.zeros(0),
                       member_start=member_start,
                       member_index=np.concatenate(indices) if indices else np.zeros(0, np.int64),
                       thresholds=thresholds)


def single_level_dbscan(src, dst, weight, n_nodes: int, k: int = 10, theta: float = 0.6) -> ClusterTree:
    """Ablation: plain graph DBSCAN at one threshold; the clusters are roots of a flat tree."""
    return tree_dbscan(src, dst, weight, n_nodes, k=k, thresholds=[theta], rho_min=0.0)


def hdbscan_tree(src, dst, weight, n_nodes: int, min_cluster_size: int = 20, min_samples: int = 10) -> ClusterTree:
    """Ablation: HDBSCAN on the affinity graph (distance 1 − e, symmetrised by the stronger edge),
    its condensed tree as a ClusterTree (threshold = the affinity at which a cluster appears)."""
    import hdbscan
    from scipy.sparse import csr_matrix

    src, dst, weight = _check_edges(src, dst, weight, n_nodes)
    distance = np.clip(1.0 - weight, 1e-6, None)  # 0 would read as "no edge" in a sparse matrix
    low, high = np.minimum(src, dst), np.maximum(src, dst)
    keep = low != high
    key = low[keep] * n_nodes + high[keep]
    order = np.argsort(key, kind="stable")
    key, distance = key[order], distance[keep][order]
    first = np.concatenate([[True], key[1:] != key[:-1]]) if len(key) else np.zeros(0, bool)
    distance = np.minimum.reduceat(distance, np.nonzero(first)[0]) if len(key) else distance
    low, high = key[first] // n_nodes, key[first] % n_nodes
    # HDBSCAN's sparse path needs one connected graph: chain the components with edges of
    # affinity 0 (distance 1), the weakest relation there is.
    n_parts, part = connected_components(csr_matrix((distance, (low, high)), shape=(n_nodes, n_nodes)),
                                         directed=False)
    if n_parts > 1:
        representative = np.unique(part, return_index=True)[1]
        low = np.concatenate([low, representative[:-1]])
        high = np.concatenate([high, representative[1:]])
        distance = np.concatenate([distance, np.ones(n_parts - 1)])
    matrix = csr_matrix((np.concatenate([distance, distance]),
                         (np.concatenate([low, high]), np.concatenate([high, low]))), shape=(n_nodes, n_nodes))
    clusterer = hdbscan.HDBSCAN(metric="precomputed", min_cluster_size=min_cluster_size,
                                min_samples=min_samples, max_dist=1.0)
    clusterer.fit(matrix.tocsr())
    raw = clusterer.condensed_tree_.to_numpy()  # (parent, child, lambda_val, child_size) records
    root = n_nodes
    clusters = sorted(set(int(c) for c in raw["child"] if c >= n_nodes))
    order = {c: i for i, c in enumerate(clusters)}  # condensed ids grow with depth
    members = {c: [] for c in clusters}
    parent_of = {int(r["child"]): int(r["parent"]) for r in raw if r["child"] >= n_nodes}
    birth = {int(r["child"]): float(r["lambda_val"]) for r in raw if r["child"] >= n_nodes}
    for r in raw[raw["child"] < n_nodes]:
        cluster = int(r["parent"])
        while cluster != root:
            members[cluster].append(int(r["child"]))
            cluster = parent_of[cluster]
    depth = {}
    for c in clusters:
        p = parent_of[c]
        depth[c] = 1 if p == root else depth[p] + 1
    lengths = [len(members[c]) for c in clusters]
    return ClusterTree(
        n_points=n_nodes,
        parent=[order[parent_of[c]] if parent_of[c] != root else -1 for c in clusters],
        level=[depth[c] for c in clusters],
        threshold=[1.0 - 1.0 / birth[c] if birth[c] > 0 else 0.0 for c in clusters],
        member_start=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        member_index=np.concatenate([np.sort(members[c]) for c in clusters]) if clusters else np.zeros(0),
    )
