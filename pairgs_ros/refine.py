"""Semantic refinement (PairGS stage SR): one full-dimension feature per tree node.

For cluster C and view v (docs/method.md, SR; the paper's supplement):

- m_major,v: the most frequent valid m_iv over i ∈ C;
- the view is kept when IoU(pixels whose ID-map Gaussian is in C, pixels of m_major,v) ≥ τ;
- W_v = (Σ_{i∈C, m_iv = m_major,v} ω_iv) · |m_major,v|;
- f_i = Σ_v [m_iv = m_major,v] W_v F_v(m_major,v) / Σ_v [m_iv = m_major,v] W_v;
- f_C = Σ_i α_i f_i / Σ_i α_i, over the i whose f_i is defined.

f_C is a mix of at most V mask features, so it is formed from per-(node, view) coefficients and
the views' feature tables: no (N, D) buffer is ever held. Nodes created at the same tree level
are disjoint, so each level is one pass of the numba kernels over all its nodes.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numba
import numpy as np
from tqdm import tqdm

from .errors import PairGSError, check_cancel
from .tree import ClusterTree


@dataclass(frozen=True)
class NodeFeatures:
    """Per tree node: ``features`` (M, D) float32, L2-normalised (zeros where ``valid`` is False),
    ``views_kept`` (M,) int the number of views that passed the IoU check."""

    features: np.ndarray
    valid: np.ndarray
    views_kept: np.ndarray


@numba.njit(parallel=True, cache=True)
def _view_pass(node_of, n_nodes, m_vn, w_vn, id_flat, mask_flat, pixel_start, mask_count, tau, major, weight):
    """Per view: majority mask of each node, IoU check, and W_v (0 for dropped views)."""
    n_views, n = m_vn.shape
    for v in numba.prange(n_views):
        n_masks = mask_count[v]
        votes = np.zeros((n_nodes, max(n_masks, 1)), np.int32)
        for i in range(n):
            c = node_of[i]
            m = m_vn[v, i]
            if c >= 0 and m >= 0:
                votes[c, m] += 1
        best = np.full(n_nodes, -1, np.int64)
        for c in range(n_nodes):
            top = 0
            for m in range(n_masks):
                if votes[c, m] > top:
                    top = votes[c, m]
                    best[c] = m
        area = np.zeros(n_nodes, np.int64)
        inter = np.zeros(n_nodes, np.int64)
        mask_area = np.zeros(max(n_masks, 1), np.int64)
        for p in range(pixel_start[v], pixel_start[v + 1]):
            m = mask_flat[p]
            if m >= 0:
                mask_area[m] += 1
            g = id_flat[p]
            if g >= 0:
                c = node_of[g]
                if c >= 0:
                    area[c] += 1
                    if m >= 0 and m == best[c]:
                        inter[c] += 1
        matched = np.zeros(n_nodes, np.float64)
        for i in range(n):
            c = node_of[i]
            if c >= 0 and best[c] >= 0 and m_vn[v, i] == best[c]:
                matched[c] += w_vn[v, i]
        for c in range(n_nodes):
            major[c, v] = best[c]
            weight[c, v] = 0.0
            if best[c] >= 0:
                union = area[c] + mask_area[best[c]] - inter[c]
                if union > 0 and inter[c] >= tau * union:
                    weight[c, v] = matched[c] * mask_area[best[c]]


@numba.njit(parallel=True, cache=True)
def _gaussian_pass(node_of, m_nv, major, weight, opacity, share):
    """share_i = α_i / Σ_v [m_iv = m_major,v] W_v, 0 where that sum is 0."""
    n, n_views = m_nv.shape
    for i in numba.prange(n):
        c = node_of[i]
        share[i] = 0.0
        if c < 0:
            continue
        total = 0.0
        for v in range(n_views):
            if weight[c, v] > 0 and m_nv[i, v] == major[c, v]:
                total += weight[c, v]
        if total > 0:
            share[i] = opacity[i] / total


@numba.njit(parallel=True, cache=True)
def _coefficient_pass(node_of, n_nodes, m_vn, major, weight, share, opacity, coef, alpha_sum):
    """coef[c, v] = W_v Σ_{i∈c, m_iv = major} share_i; alpha_sum[c] = Σ α_i over defined f_i."""
    n_views, n = m_vn.shape
    for v in numba.prange(n_views):
        acc = np.zeros(n_nodes, np.float64)
        for i in range(n):
            c = node_of[i]
            if c >= 0 and share[i] > 0 and m_vn[v, i] == major[c, v]:
                acc[c] += share[i]
        for c in range(n_nodes):
            coef[c, v] = weight[c, v] * acc[c]
    for i in range(n):
        c = node_of[i]
        if c >= 0 and share[i] > 0:
            alpha_sum[c] += opacity[i]


def refine(tree: ClusterTree, m_iv: np.ndarray, weight: np.ndarray, id_maps: Sequence[np.ndarray],
           masks: Sequence[np.ndarray], feature_tables: Callable[[int], np.ndarray], opacities: np.ndarray,
           tau: float = 0.5, progress: bool = True, cancel: Optional[threading.Event] = None) -> NodeFeatures:
    """Cluster features for every node of ``tree``.

    Parameters
    ----------
    m_iv, weight : (N, V)
        Mask codes and contributions from stage IN.
    id_maps : V arrays (H_v, W_v) int
        Per pixel the Gaussian of maximal weight (−1 none).
    masks : V arrays (H_v, W_v) int
        The views' mask-id maps (−1 none) at the level m_iv was computed with.
    feature_tables : callable v -> (M_v, D) array
        The full-dimension feature of each local mask id of view v (read on demand).
    opacities : (N,)
    tau : float
        IoU threshold of the view check.
    cancel : threading.Event, optional
        When set, stops before the next level with BuildCancelled.
    """
    n, n_views = m_iv.shape
    if weight.shape != (n, n_views) or len(id_maps) != n_views or len(masks) != n_views:
        raise PairGSError("refinement inputs disagree on the number of Gaussians or views")
    if not 0 < tau <= 1:
        raise PairGSError(f"IoU threshold tau must lie in (0, 1], got {tau}")
    m_nv = np.ascontiguousarray(m_iv, np.int16)
    m_vn = np.ascontiguousarray(m_nv.T)
    w_vn = np.ascontiguousarray(np.asarray(weight, np.float32).T)
    id_flat = np.concatenate([np.asarray(a, np.int64).ravel() for a in id_maps])
    mask_flat = np.concatenate([np.asarray(a, np.int64).ravel() for a in masks])
    pixel_start = np.concatenate([[0], np.cumsum([np.size(a) for a in masks])]).astype(np.int64)
    if len(id_flat) != len(mask_flat):
        raise PairGSError("ID maps and mask maps differ in size")
    mask_count = np.array([int(np.max(a)) + 1 if np.size(a) else 0 for a in masks], np.int64)
    opacity = np.asarray(opacities, np.float64)

    m_nodes = len(tree)
    major = np.full((m_nodes, n_views), -1, np.int64)
    coef = np.zeros((m_nodes, n_views), np.float64)
    alpha_sum = np.zeros(m_nodes, np.float64)
    levels = sorted(set(tree.level.tolist()))
    for level in tqdm(levels, desc="SR: refine levels", unit="level", disable=not progress, leave=False):
        check_cancel(cancel)
        nodes = np.nonzero(tree.level == level)[0]
        node_of = np.full(n, -1, np.int64)
        for local, node in enumerate(nodes):
            node_of[tree.members(node)] = local
        k = len(nodes)
        level_major = np.empty((k, n_views), np.int64)
        level_weight = np.empty((k, n_views), np.float64)
        _view_pass(node_of, k, m_vn, w_vn, id_flat, mask_flat, pixel_start, mask_count, tau,
                   level_major, level_weight)
        share = np.empty(n, np.float64)
        _gaussian_pass(node_of, m_nv, level_major, level_weight, opacity, share)
        level_coef = np.empty((k, n_views), np.float64)
        level_alpha = np.zeros(k, np.float64)
        _coefficient_pass(node_of, k, m_vn, level_major, level_weight, share, opacity, level_coef, level_alpha)
        major[nodes], coef[nodes], alpha_sum[nodes] = level_major, level_coef, level_alpha

    features = None
    for v in range(n_views):
        used = np.nonzero(coef[:, v] > 0)[0]
        table = np.asarray(feature_tables(v), np.float32)
        if features is None:
            features = np.zeros((m_nodes, table.shape[1]), np.float64)
        if used.size:
            features[used] += coef[used, v, None] * table[major[used, v]]
    if features is None:
        raise PairGSError("no views to refine with")
    valid = alpha_sum > 0
    features[valid] /= alpha_sum[valid, None]
    norms = np.linalg.norm(features, axis=1)
    valid &= norms > 0
    features[valid] /= norms[valid, None]
    features[~valid] = 0.0
    return NodeFeatures(features=features.astype(np.float32), valid=valid,
                        views_kept=(coef > 0).sum(axis=1).astype(np.int64))
