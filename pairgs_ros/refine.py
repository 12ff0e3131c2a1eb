"""Semantic refinement (PairGS stage SR): one full-dimension feature per tree node.

For cluster C and view v (docs/method.md, SR; the paper's supplement):

- m_major,v: the most frequent valid m_iv over i ∈ C;
- the view is kept when the IoU of C with m_major,v is at least τ, measured in contributions
  (``view_check="contribution"``, the default): between C's Gaussians with a valid m_iv and the
  Gaussians whose m_iv is m_major,v, each counted ω_iv; or in pixels (``"id-map"``, the paper's
  rule): between the pixels whose ID-map Gaussian is in C and the pixels of m_major,v;
- W_v = (Σ_{i∈C, m_iv = m_major,v} ω_iv) · |m_major,v|;
- f_i = Σ_v [m_iv = m_major,v] W_v F_v(m_major,v) / Σ_v [m_iv = m_major,v] W_v;
- f_C = Σ_i α_i f_i / Σ_i α_i, over the i whose f_i is defined.

f_C is a mix of at most V mask features, so it is formed from per-(node, view) coefficients and
the views' feature tables: no (N, D) buffer is ever held. Every quantity of a node depends on
its own members only, so nodes run in parallel (dealt to threads by size), each reading its
members' rows of the (N, V) statistics and, for the pixel rule, its members' pixels: the ID maps
are regrouped once into per-Gaussian runs of (view, mask, pixel count), so no pass scans every
pixel per level.

Why contributions: a Gaussian of a trained capture is often large and overlaps its neighbours,
so it is the ID-map Gaussian of many pixels beyond its mask, and the pixel IoU of a whole object
falls below τ in most views. Its contribution ω_iv counts it once, by what it renders, and its
label m_iv already says which mask its footprint peaks in (docs/method.md, deviations).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numba
import numpy as np
from tqdm import tqdm

from .cluster_tree import ClusterTree
from .errors import PairGSError, check_cancel
from .params import VIEW_CHECKS
from .raster.numba_backend import deal


@dataclass(frozen=True)
class NodeFeatures:
    """Per tree node: ``features`` (M, D) float32, L2-normalised (zeros where ``valid`` is False),
    ``views_kept`` (M,) int the number of views that passed the IoU check."""

    features: np.ndarray
    valid: np.ndarray
    views_kept: np.ndarray


@numba.njit(cache=True)
def _count_runs(id_flat, mask_flat, runs):
    """runs[g] += the number of runs of equal (Gaussian, mask) in one view's pixels."""
    previous_g, previous_m = -1, -1
    for p in range(id_flat.shape[0]):
        g, m = id_flat[p], mask_flat[p]
        if g >= 0 and (g != previous_g or m != previous_m):
            runs[g] += 1
        previous_g, previous_m = g, m


@numba.njit(cache=True)
def _fill_runs(id_flat, mask_flat, view, cursor, run_view, run_mask, run_count):
    """Append one view's runs to each Gaussian's (view, mask, count) list at ``cursor[g]``."""
    previous_g, previous_m = -1, -1
    for p in range(id_flat.shape[0]):
        g, m = id_flat[p], mask_flat[p]
        if g < 0:
            previous_g = -1
            continue
        if g != previous_g or m != previous_m:
            run_view[cursor[g]] = view
            run_mask[cursor[g]] = m
            run_count[cursor[g]] = 0
            cursor[g] += 1
        run_count[cursor[g] - 1] += 1
        previous_g, previous_m = g, m


@numba.njit(cache=True)
def _mask_weights(m_nv, w_nv, mask_start, mask_weight):
    """mask_weight[mask_start[v] + m] = Σ ω_iv over the Gaussians i with m_iv = m."""
    for i in range(m_nv.shape[0]):
        for v in range(m_nv.shape[1]):
            if m_nv[i, v] >= 0:
                mask_weight[mask_start[v] + m_nv[i, v]] += w_nv[i, v]


@numba.njit(parallel=True, cache=True)
def _node_pass(nodes, worker_start, member_start, member_index, m_nv, w_nv, run_start, run_view, run_mask,
               run_count, mask_start, mask_area, mask_weight, by_pixels, opacity, tau, major, coef, alpha_sum):
    """Per node c: m_major,v, the IoU check, W_v and the coefficients coef[c, v], alpha_sum[c].

    ``by_pixels`` checks with the ID-map runs and ``mask_area``, else with contributions and
    ``mask_weight`` (per mask, Σ ω_iv over the Gaussians labelled with it). Sums run over
    members in increasing index, views in increasing order (as a per-view scan over all
    Gaussians would form them).
    """
    n_views = m_nv.shape[1]
    max_masks = 1
    for v in range(n_views):
        max_masks = max(max_masks, mask_start[v + 1] - mask_start[v])
    for worker in numba.prange(worker_start.shape[0] - 1):
        votes = np.zeros((n_views, max_masks), np.int32)
        area = np.zeros(n_views, np.int64)
        inter = np.zeros(n_views, np.int64)
        matched = np.zeros(n_views, np.float64)
        labelled = np.zeros(n_views, np.float64)
        weight = np.zeros(n_views, np.float64)
        acc = np.zeros(n_views, np.float64)
        for q in range(worker_start[worker], worker_start[worker + 1]):
            c = nodes[q]
            members = member_index[member_start[c]:member_start[c + 1]]
            votes[:] = 0
            area[:] = 0
            inter[:] = 0
            matched[:] = 0.0
            labelled[:] = 0.0
            acc[:] = 0.0
            for i in members:
                for v in range(n_views):
                    m = m_nv[i, v]
                    if m >= 0:
                        votes[v, m] += 1
            for v in range(n_views):  # the most frequent valid mask, the lowest id on ties
                top, best = 0, -1
                for m in range(mask_start[v + 1] - mask_start[v]):
                    if votes[v, m] > top:
                        top, best = votes[v, m], m
                major[c, v] = best
            for i in members:
                for r in range(run_start[i], run_start[i + 1]):
                    v = run_view[r]
                    area[v] += run_count[r]
                    if run_mask[r] >= 0 and run_mask[r] == major[c, v]:
                        inter[v] += run_count[r]
                for v in range(n_views):
                    if m_nv[i, v] >= 0:
                        labelled[v] += w_nv[i, v]
                        if m_nv[i, v] == major[c, v]:
                            matched[v] += w_nv[i, v]
            for v in range(n_views):
                weight[v] = 0.0
                if major[c, v] >= 0:
                    best_area = mask_area[mask_start[v] + major[c, v]]
                    if by_pixels:
                        union = area[v] + best_area - inter[v]
                        kept = union > 0 and inter[v] >= tau * union
                    else:
                        union = labelled[v] + mask_weight[mask_start[v] + major[c, v]] - matched[v]
                        kept = union > 0 and matched[v] >= tau * union
                    if kept:
                        weight[v] = matched[v] * best_area
            # share_i = α_i / Σ_v [m_iv = m_major,v] W_v; coef[c, v] = W_v Σ_{m_iv = m_major,v} share_i
            for i in members:
                total = 0.0
                for v in range(n_views):
                    if weight[v] > 0 and m_nv[i, v] == major[c, v]:
                        total += weight[v]
                if total > 0:
                    share = opacity[i] / total
                    if share > 0:
                        for v in range(n_views):
                            if m_nv[i, v] == major[c, v]:
                                acc[v] += share
                        alpha_sum[c] += opacity[i]
            for v in range(n_views):
                coef[c, v] = weight[v] * acc[v]


def refine(tree: ClusterTree, m_iv: np.ndarray, weight: np.ndarray, id_maps: Sequence[np.ndarray],
           masks: Sequence[np.ndarray], feature_tables: Callable[[int], np.ndarray], opacities: np.ndarray,
           tau: float = 0.5, view_check: str = "contribution", progress: bool = True,
           cancel: Optional[threading.Event] = None) -> NodeFeatures:
    """Cluster features for every node of ``tree``.

    Parameters
    ----------
    m_iv, weight : (N, V)
        Mask codes and contributions from stage IN.
    id_maps : V arrays (H_v, W_v) int
        Per pixel the Gaussian of maximal weight (−1 none); read by the ``"id-map"`` check only.
    masks : V arrays (H_v, W_v) int
        The views' mask-id maps (−1 none) at the level m_iv was computed with.
    feature_tables : callable v -> (M_v, D) array
        The full-dimension feature of each local mask id of view v (read on demand).
    opacities : (N,)
    tau : float
        IoU threshold of the view check.
    view_check : {"contribution", "id-map"}
        What the view check's IoU counts: contributions ω_iv of labelled Gaussians, or ID-map
        pixels (the paper's rule).
    cancel : threading.Event, optional
        When set, stops before the next level with BuildCancelled.
    """
    n, n_views = m_iv.shape
    if weight.shape != (n, n_views) or len(id_maps) != n_views or len(masks) != n_views:
        raise PairGSError("refinement inputs disagree on the number of Gaussians or views")
    if not 0 < tau <= 1:
        raise PairGSError(f"IoU threshold tau must lie in (0, 1], got {tau}")
    if view_check not in VIEW_CHECKS:
        raise PairGSError(f"view check must be one of {', '.join(VIEW_CHECKS)}, got {view_check!r}")
    by_pixels = view_check == "id-map"
    m_nv = np.ascontiguousarray(m_iv, np.int16)
    w_nv = np.ascontiguousarray(weight, np.float32)
    if any(np.shape(a) != np.shape(b) for a, b in zip(id_maps, masks)):
        raise PairGSError("ID maps and mask maps differ in size")
    mask_count = np.array([int(np.max(a)) + 1 if np.size(a) else 0 for a in masks], np.int64)
    if n_views > np.iinfo(np.int16).max or mask_count.max(initial=0) > np.iinfo(np.int16).max:
        raise PairGSError(f"refinement handles at most 32767 views and masks per view, got {n_views} views "
                          f"and {mask_count.max(initial=0)} masks")
    mask_start = np.concatenate([[0], np.cumsum(mask_count)]).astype(np.int64)
    flat = [(np.asarray(ids).ravel(), np.asarray(mask).ravel()) for ids, mask in zip(id_maps, masks)]
    mask_area = np.zeros(mask_start[-1], np.int64)
    runs = np.zeros(n, np.int64)
    for v, (ids, mask) in enumerate(flat):
        mask_area[mask_start[v]:mask_start[v + 1]] = np.bincount(mask[mask >= 0], minlength=mask_count[v])
        if by_pixels:
            _count_runs(ids, mask, runs)
    run_start = np.concatenate([[0], np.cumsum(runs)]).astype(np.int64)
    run_view = np.empty(run_start[-1], np.int16)
    run_mask = np.empty(run_start[-1], np.int16)
    run_count = np.empty(run_start[-1], np.int32)
    cursor = run_start[:-1].copy()
    for v, (ids, mask) in enumerate(flat if by_pixels else ()):
        _fill_runs(ids, mask, v, cursor, run_view, run_mask, run_count)
    mask_weight = np.zeros(mask_start[-1], np.float64)
    _mask_weights(m_nv, w_nv, mask_start, mask_weight)
    opacity = np.asarray(opacities, np.float64)

    m_nodes = len(tree)
    major = np.full((m_nodes, n_views), -1, np.int64)
    coef = np.zeros((m_nodes, n_views), np.float64)
    alpha_sum = np.zeros(m_nodes, np.float64)
    sizes = tree.size()
    levels = sorted(set(tree.level.tolist()))
    for level in tqdm(levels, desc="SR: refine levels", unit="level", disable=not progress, leave=False):
        check_cancel(cancel)
        nodes = np.nonzero(tree.level == level)[0]
        order, worker_start = deal(sizes[nodes], numba.get_num_threads())
        _node_pass(nodes[order], worker_start, tree.member_start, tree.member_index, m_nv, w_nv, run_start,
                   run_view, run_mask, run_count, mask_start, mask_area, mask_weight, by_pixels, opacity, float(tau),
                   major, coef, alpha_sum)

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
