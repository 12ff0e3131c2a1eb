"""The cluster tree: a forest of nested clusters of a scene's Gaussians, and its file.

What TreeDBSCAN (:mod:`.tree`) builds and what queries (:mod:`.query`) and the model file
(:mod:`.cache`) read. It needs numpy alone, so a node restarting from its cache loads it without
the numba kernels that build it.
"""

from __future__ import annotations

import json
from typing import List, Optional, Sequence

import numpy as np

from .errors import PairGSError, PathLike
from .io.atomic import atomic_path
from .io.npz import read_npz

TREE_FORMAT = "pairgs-cluster-tree/1"


class ClusterTree:
    """A forest of nested clusters of ``n_points`` points.

    Nodes are numbered 0..M−1 in creation order (parents before children). Members are stored
    in CSR form: node ``i`` holds ``member_index[member_start[i]:member_start[i + 1]]``.

    Parameters
    ----------
    n_points : int
    parent : (M,) int, the parent node of each node (−1 for a root)
    level : (M,) int, the level (1 = roots) each node was made at
    threshold : (M,) float, the threshold θ of that level
    member_start : (M + 1,) int, non-decreasing offsets into ``member_index``
    member_index : (sum of sizes,) int, the points of each node in turn
    thresholds : (L,) float, every level's threshold (empty when the builder had none)
    """

    def __init__(self, n_points: int, parent: np.ndarray, level: np.ndarray, threshold: np.ndarray,
                 member_start: np.ndarray, member_index: np.ndarray, thresholds: Sequence[float] = ()):
        self.n_points = int(n_points)
        self.parent = np.asarray(parent, np.int64)
        self.level = np.asarray(level, np.int64)
        self.threshold = np.asarray(threshold, np.float64)
        self.member_start = np.asarray(member_start, np.int64)
        self.member_index = np.asarray(member_index, np.int64)
        self.thresholds = np.asarray(thresholds, np.float64)
        m = len(self.parent)
        if not (len(self.level) == len(self.threshold) == m and len(self.member_start) == m + 1):
            raise PairGSError("cluster tree arrays have inconsistent lengths")
        if m and (self.member_start[-1] != len(self.member_index) or np.any(np.diff(self.member_start) < 0)):
            raise PairGSError("cluster tree member offsets are inconsistent")
        if np.any(self.parent >= np.arange(m)):
            raise PairGSError("cluster tree parents must precede their children")

    def __len__(self) -> int:
        return len(self.parent)

    def members(self, node: int) -> np.ndarray:
        return self.member_index[self.member_start[node]:self.member_start[node + 1]]

    def union(self, nodes: Sequence[int]) -> np.ndarray:
        """(K,) int64 sorted: the points of any of ``nodes`` (a mask, not np.unique: O(N) instead
        of sorting K)."""
        mask = np.zeros(self.n_points, bool)
        for node in nodes:
            mask[self.members(node)] = True
        return np.flatnonzero(mask)

    def size(self, node: Optional[int] = None):
        sizes = np.diff(self.member_start)
        return sizes if node is None else int(sizes[node])

    def roots(self) -> np.ndarray:
        return np.nonzero(self.parent < 0)[0]

    def children(self, node: int) -> np.ndarray:
        return np.nonzero(self.parent == node)[0]

    def ancestors(self, node: int) -> List[int]:
        chain, node = [], int(self.parent[node])
        while node >= 0:
            chain.append(node)
            node = int(self.parent[node])
        return chain

    def descendants(self, node: int) -> np.ndarray:
        """(M,) bool: the nodes nested below ``node``, itself excluded (one pass in creation
        order: the constructor checks that parents precede their children)."""
        below, parents = [False] * len(self), self.parent.tolist()  # lists: a Python pass over numpy scalars is slower
        for child in range(node + 1, len(self)):
            parent = parents[child]
            below[child] = parent == node or (parent > node and below[parent])
        return np.array(below, bool)

    def nested(self, a: int, b: int) -> bool:
        """Whether one of the two nodes contains the other."""
        return a == b or a in self.ancestors(b) or b in self.ancestors(a)

    def labels(self, level: Optional[int] = None) -> np.ndarray:
        """(n_points,) id of the deepest node holding each point, among nodes of level ≤ ``level``
        (all levels when None); −1 for points in none."""
        out = np.full(self.n_points, -1, np.int64)
        for node in range(len(self)):  # parents precede children, so deeper nodes overwrite
            if level is None or self.level[node] <= level:
                out[self.members(node)] = node
        return out

    def save(self, path: PathLike) -> None:
        """Write as .npz (no pickled objects), atomically."""
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, **self.to_arrays())

    def to_arrays(self, prefix: str = "") -> dict:
        meta = json.dumps({"format": TREE_FORMAT, "n_points": self.n_points})
        return {f"{prefix}meta": np.array(meta), f"{prefix}parent": self.parent, f"{prefix}level": self.level,
                f"{prefix}threshold": self.threshold, f"{prefix}member_start": self.member_start,
                f"{prefix}member_index": self.member_index, f"{prefix}thresholds": self.thresholds}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> "ClusterTree":
        try:
            meta = json.loads(str(arrays[f"{prefix}meta"]))
            if meta.get("format") != TREE_FORMAT:
                raise PairGSError(f"not a cluster tree of format {TREE_FORMAT}")
            return cls(meta["n_points"], arrays[f"{prefix}parent"], arrays[f"{prefix}level"],
                       arrays[f"{prefix}threshold"], arrays[f"{prefix}member_start"],
                       arrays[f"{prefix}member_index"], arrays[f"{prefix}thresholds"])
        except (KeyError, ValueError, TypeError, AttributeError, RecursionError) as exc:
            raise PairGSError(f"not a cluster tree ({type(exc).__name__}: {exc})") from None

    @classmethod
    def load(cls, path: PathLike) -> "ClusterTree":
        arrays = read_npz(path)
        try:
            return cls.from_arrays(arrays)
        except PairGSError as exc:
            raise exc.with_path(path) from None
