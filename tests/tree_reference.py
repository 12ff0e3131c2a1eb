"""An independent, deliberately plain reference of TreeDBSCAN (the paper's Algorithm 1).

One parent cluster at a time, with Python sets and loops, straight from docs/method.md:

- core at θ inside a group: the node has at least k out-edges, every one of them stays inside
  the group and has e ≥ θ;
- clusters: weakly connected components of core nodes over core→core edges with e ≥ θ; a non-core
  member reached from a core node by an edge with e ≥ θ joins the cluster of its strongest such
  edge (ties: the lower source); every other member is noise;
- level 1 splits the whole graph; at each later level every surviving group is split on its own
  members: fewer than two children carry the group on unchanged (noise members included), a
  split covering less than rho_min of the group is dropped and the group stops, otherwise the
  children become tree nodes under it and the groups of the next level.
"""

from collections import defaultdict


def reference_dbscan(members, out_edges, k, theta):
    """Clusters (list of sets) of one graph-DBSCAN pass restricted to ``members``."""
    members = set(members)
    core = {i for i in members
            if len(out_edges[i]) >= k and all(j in members and w >= theta for j, w in out_edges[i])}
    parent = {i: i for i in core}

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in sorted(core):
        for j, w in out_edges[i]:
            if j in core and w >= theta:
                a, b = find(i), find(j)
                if a != b:
                    parent[max(a, b)] = min(a, b)
    clusters = defaultdict(set)
    for i in core:
        clusters[find(i)].add(i)
    best = {}  # border node -> (weight, source)
    for i in sorted(core):
        for j, w in out_edges[i]:
            if j in members and j not in core and w >= theta:
                if j not in best or w > best[j][0]:
                    best[j] = (w, i)
    for j, (_, i) in best.items():
        clusters[find(i)].add(j)
    return list(clusters.values())


def reference_tree(src, dst, weight, n, k, thresholds, rho_min, part_weight=None, part_levels=0):
    """The tree as a set of (members, parent members or None, level) triples of frozensets; the
    last ``part_levels`` levels use min(weight, part_weight)."""
    out_edges = defaultdict(list)
    for i, j, w in zip(src, dst, weight):
        out_edges[int(i)].append((int(j), float(w)))
    nodes = set()
    groups = []  # (members, the tree node they descend from)
    for level, theta in enumerate(thresholds, start=1):
        if part_levels and level == len(thresholds) - part_levels + 1:
            out_edges = defaultdict(list)
            for i, j, w, p in zip(src, dst, weight, part_weight):
                out_edges[int(i)].append((int(j), min(float(w), float(p))))
        if level == 1:
            for cluster in reference_dbscan(range(n), out_edges, k, theta):
                node = frozenset(cluster)
                nodes.add((node, None, 1))
                groups.append((node, node))
            continue
        next_groups = []
        for members, node in groups:
            children = reference_dbscan(members, out_edges, k, theta)
            if len(children) < 2:
                next_groups.append((members, node))
            elif sum(map(len, children)) / len(members) >= rho_min:
                for child in map(frozenset, children):
                    nodes.add((child, node, level))
                    next_groups.append((child, child))
        groups = next_groups
    return nodes


def tree_as_triples(tree):
    """The same triples from a ClusterTree."""
    members = [frozenset(tree.members(i).tolist()) for i in range(len(tree))]
    return {(members[i], members[tree.parent[i]] if tree.parent[i] >= 0 else None, int(tree.level[i]))
            for i in range(len(tree))}
