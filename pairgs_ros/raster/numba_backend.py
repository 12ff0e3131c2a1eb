"""CPU back end: one global depth sort, front-to-back splatting in parallel over image bands.

Written by hand in numba because no library rasterizes Gaussians on the CPU (gsplat and the
INRIA rasterizer are CUDA-only). Each band of rows owns its pixels' state (transmittance, stop
flag, best weight, colour), so bands run in parallel without locks. A Gaussian whose footprint
spans several bands gets one *entry* per band; per-Gaussian sums are accumulated per entry and
reduced afterwards, which keeps the parallel part race-free with O(entries) memory instead of a
(threads × N) buffer. The Gaussians are first gathered into depth order, so that every pass
reads them sequentially (random access in depth order costs more than the splatting itself).
"""

from __future__ import annotations

import numba
import numpy as np

from .conventions import ALPHA_MAX, ALPHA_MIN, T_MIN, ProjectedCPU

_ALPHA_MAX = np.float32(ALPHA_MAX)
_ALPHA_MIN = np.float32(ALPHA_MIN)
_T_MIN = np.float32(T_MIN)


@numba.njit(parallel=True, cache=True)
def _gather_and_bin(order, splat, bounds, colors, n_bands, band_height, n_chunks):
    """The Gaussians in depth order (sequential reads from here on) and their band entries."""
    k = order.shape[0]
    splat_k = np.empty((k, 6), np.float32)
    bounds_k = np.empty((k, 4), np.int32)
    colors_k = np.empty((k if colors.shape[0] else 0, 3), np.float32)
    for j in numba.prange(k):
        g = order[j]
        for c in range(6):
            splat_k[j, c] = splat[g, c]
        for c in range(4):
            bounds_k[j, c] = bounds[g, c]
        if colors.shape[0]:
            for c in range(3):
                colors_k[j, c] = colors[g, c]
    # Binning in parallel over contiguous depth ranges: each range fills its own slots of every
    # band, after the slots of the ranges in front of it, so bands stay in depth order.
    n_chunks = max(1, min(k, n_chunks))
    chunk = (k + n_chunks - 1) // n_chunks
    counts = np.zeros((n_chunks, n_bands), np.int64)
    for c in numba.prange(n_chunks):
        for j in range(c * chunk, min(k, (c + 1) * chunk)):
            for b in range(bounds_k[j, 2] // band_height, bounds_k[j, 3] // band_height + 1):
                counts[c, b] += 1
    start = np.zeros(n_bands + 1, np.int64)
    for b in range(n_bands):
        start[b + 1] = start[b] + counts[:, b].sum()
    offsets = np.empty((n_chunks, n_bands), np.int64)
    for b in range(n_bands):
        running = start[b]
        for c in range(n_chunks):
            offsets[c, b] = running
            running += counts[c, b]
    entries = np.empty(start[-1], np.int32)
    for c in numba.prange(n_chunks):
        for j in range(c * chunk, min(k, (c + 1) * chunk)):
            for b in range(bounds_k[j, 2] // band_height, bounds_k[j, 3] // band_height + 1):
                entries[offsets[c, b]] = j
                offsets[c, b] += 1
    return splat_k, bounds_k, colors_k, entries, start


@numba.njit(parallel=True, fastmath=True, cache=True)
def _splat_bands(entries, start, band_height, width, height, splat, bounds, colors, pixel_features,
                 pixel_valid, entry_weight, entry_max_w, entry_max_px, entry_feature, entry_feature_w,
                 transmittance, best_w, best_rank, rgb, evaluations, visits):
    n_bands = start.shape[0] - 1
    n_feat = pixel_features.shape[2]
    with_rgb = colors.shape[0] > 0
    for b in numba.prange(n_bands):
        row_lo = b * band_height
        row_hi = min(height, row_lo + band_height) - 1
        count = 0
        visited = 0
        for e in range(start[b], start[b + 1]):
            j = entries[e]
            u, v = splat[j, 0], splat[j, 1]
            ca, cb, cc, o = splat[j, 2], splat[j, 3], splat[j, 4], splat[j, 5]
            # Below this exponent α < 1/255 for sure (with a margin for rounding), so exp is
            # skipped there; near the threshold the exact test below decides.
            power_floor = np.log(_ALPHA_MIN / o) - np.float32(1e-3)
            sum_w = np.float32(0.0)
            max_w = np.float32(0.0)
            max_px = -1
            y_lo, y_hi = max(bounds[j, 2], row_lo), min(bounds[j, 3], row_hi)
            visited += max(0, y_hi - y_lo + 1) * (bounds[j, 1] - bounds[j, 0] + 1)
            for y in range(y_lo, y_hi + 1):
                dy = np.float32(y) + np.float32(0.5) - v
                for x in range(bounds[j, 0], bounds[j, 1] + 1):
                    t = transmittance[y, x]
                    if t < np.float32(0.0):  # stopped: -T keeps the final transmittance
                        continue
                    count += 1
                    dx = np.float32(x) + np.float32(0.5) - u
                    power = np.float32(-0.5) * (ca * dx * dx + cc * dy * dy) - cb * dx * dy
                    if power > np.float32(0.0) or power < power_floor:
                        continue
                    alpha = min(_ALPHA_MAX, o * np.exp(power))
                    if alpha < _ALPHA_MIN:
                        continue
                    test_t = t * (np.float32(1.0) - alpha)
                    if test_t < _T_MIN:
                        transmittance[y, x] = -t
                        continue
                    w = alpha * t
                    transmittance[y, x] = test_t
                    sum_w += w
                    if w > max_w:
                        max_w = w
                        max_px = y * width + x
                    if w > best_w[y, x]:
                        best_w[y, x] = w
                        best_rank[y, x] = j
                    if with_rgb:
                        for k in range(3):
                            rgb[y, x, k] += w * colors[j, k]
                    if n_feat > 0 and pixel_valid[y, x]:
                        entry_feature_w[e] += w
                        for k in range(n_feat):
                            entry_feature[e, k] += w * pixel_features[y, x, k]
            entry_weight[e] = sum_w
            entry_max_w[e] = max_w
            entry_max_px[e] = max_px
        evaluations[b] = count
        visits[b] = visited


@numba.njit(parallel=True, cache=True)
def _reduce_entries(order, entries, entry_weight, entry_max_w, entry_max_px, entry_feature, entry_feature_w,
                    best_rank, weight, max_px, feature_sum, feature_w, id_map):
    """Per-entry sums into per-Gaussian ones (original indices), and ranks into Gaussian ids.

    Sums are formed in depth-rank order first (within a band entries come in rank order, so
    this reads and writes nearly sequentially), then scattered to the original indices in
    parallel (every rank has its own Gaussian, so the writes never collide).
    """
    k = order.shape[0]
    n_feat = entry_feature.shape[1]
    weight_k = np.zeros(k, np.float32)
    max_w_k = np.zeros(k, np.float32)
    max_px_k = np.full(k, -1, np.int64)
    feature_k = np.zeros((k if n_feat else 0, n_feat), np.float32)
    feature_w_k = np.zeros(k if n_feat else 0, np.float32)
    # Entries are in band order, so on equal maxima the lower (earlier) pixel is kept.
    for e in range(entries.shape[0]):
        j = entries[e]
        weight_k[j] += entry_weight[e]
        if entry_max_w[e] > max_w_k[j]:
            max_w_k[j] = entry_max_w[e]
            max_px_k[j] = entry_max_px[e]
        if n_feat > 0:
            feature_w_k[j] += entry_feature_w[e]
            for c in range(n_feat):
                feature_k[j, c] += entry_feature[e, c]
    for j in numba.prange(k):
        g = order[j]
        weight[g] = weight_k[j]
        max_px[g] = max_px_k[j]
        if n_feat > 0:
            feature_w[g] = feature_w_k[j]
            for c in range(n_feat):
                feature_sum[g, c] = feature_k[j, c]
    for y in numba.prange(best_rank.shape[0]):
        for x in range(best_rank.shape[1]):
            id_map[y, x] = order[best_rank[y, x]] if best_rank[y, x] >= 0 else -1


def default_band_height(height: int) -> int:
    """Several bands per thread balance the load; fewer rows per band duplicate more entries."""
    return max(4, min(32, height // (4 * numba.get_num_threads()) or 1))


def rasterize(projected: ProjectedCPU, width: int, height: int, colors=None, pixel_features=None,
              pixel_valid=None, band_height=None):
    """Composite one view; see :func:`pairgs_ros.raster.view_stats` for the meaning of outputs.

    Parameters
    ----------
    projected : ProjectedCPU
    colors : (N, 3) float32, optional
    pixel_features : (H, W, D) float32, optional, with pixel_valid (H, W) bool
        The feature of each pixel's mask; the weighted sums over valid pixels are returned.

    Returns a dict of numpy arrays: weight (N,), max_px (N,), id_map (H, W), alpha (H, W),
    rgb (H, W, 3) or None, feature_sum (N, D) and feature_weight (N,) or None, the number of
    splat-pixel evaluations (α computed: footprint pixels reached before their pixel stopped)
    and of footprint pairs (every (Gaussian, pixel) of the clipped 3σ boxes, stopped or not).
    """
    n = projected.splat.shape[0]
    band_height = band_height or default_band_height(height)
    n_bands = (height + band_height - 1) // band_height
    order = projected.order()
    with_rgb = colors is not None
    colors = np.ascontiguousarray(colors, np.float32) if with_rgb else np.zeros((0, 3), np.float32)
    splat, bounds, colors_k, entries, start = _gather_and_bin(order, projected.splat, projected.bounds, colors,
                                                              n_bands, band_height, 8 * numba.get_num_threads())
    n_entries = entries.shape[0]
    n_feat = 0 if pixel_features is None else pixel_features.shape[2]
    if pixel_features is None:
        pixel_features = np.zeros((1, 1, 0), np.float32)
        pixel_valid = np.zeros((1, 1), np.bool_)

    entry_weight = np.empty(n_entries, np.float32)
    entry_max_w = np.empty(n_entries, np.float32)
    entry_max_px = np.empty(n_entries, np.int64)
    entry_feature = np.zeros((n_entries if n_feat else 0, n_feat), np.float32)
    entry_feature_w = np.zeros(n_entries if n_feat else 0, np.float32)
    transmittance = np.ones((height, width), np.float32)
    best_w = np.zeros((height, width), np.float32)
    best_rank = np.full((height, width), -1, np.int32)
    rgb = np.zeros((height, width, 3) if with_rgb else (1, 1, 3), np.float32)
    evaluations = np.zeros(n_bands, np.int64)
    visits = np.zeros(n_bands, np.int64)
    _splat_bands(entries, start, band_height, width, height, splat, bounds, colors_k,
                 np.ascontiguousarray(pixel_features, np.float32), np.ascontiguousarray(pixel_valid, np.bool_),
                 entry_weight, entry_max_w, entry_max_px, entry_feature, entry_feature_w,
                 transmittance, best_w, best_rank, rgb, evaluations, visits)

    weight = np.zeros(n, np.float32)
    max_px = np.full(n, -1, np.int64)
    feature_sum = np.zeros((n if n_feat else 0, n_feat), np.float32)
    feature_w = np.zeros(n if n_feat else 0, np.float32)
    id_map = np.empty((height, width), np.int64)
    _reduce_entries(order, entries, entry_weight, entry_max_w, entry_max_px, entry_feature, entry_feature_w,
                    best_rank, weight, max_px, feature_sum, feature_w, id_map)
    out = {"weight": weight, "max_px": max_px, "id_map": id_map, "alpha": np.float32(1.0) - np.abs(transmittance),
           "rgb": rgb if with_rgb else None, "feature_sum": None, "feature_weight": None,
           "evaluations": int(evaluations.sum()), "footprint_pairs": int(visits.sum())}
    if n_feat:
        out["feature_sum"], out["feature_weight"] = feature_sum, feature_w
    return out
