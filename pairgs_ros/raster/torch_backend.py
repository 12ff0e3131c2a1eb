"""Device-agnostic back end in pure torch: tile-based, the path on a CUDA host.

Gaussians are binned into 16×16 tiles (one (tile, Gaussian) pair per overlapped tile, sorted
by tile then depth, as the INRIA rasterizer does). Tiles are processed in chunks: each chunk
evaluates α for every (pixel, pair) of its tiles at once, composites with a cumulative product
along the depth axis and applies the early stop as a mask, so no Python loop runs per pixel or
per Gaussian. Chunk size bounds the memory (``budget`` elements per temporary).
"""

from __future__ import annotations

import torch

from .conventions import (
    ALPHA_MAX,
    ALPHA_MIN,
    T_MIN,
    CompositeResult,
    Projected,
    as_numpy,
    depth_order,
    footprint_bounds,
)


def _tile_pairs(order, bounds, width, tile):
    """(tile id, Gaussian) pairs sorted by tile then depth rank; Gaussians in ``order``."""
    x0, x1, y0, y1 = (b[order] for b in bounds)
    keep = (x0 <= x1) & (y0 <= y1)
    gauss = order[keep]
    x0, x1, y0, y1 = x0[keep], x1[keep], y0[keep], y1[keep]
    tiles_x = (width + tile - 1) // tile
    tx0, ty0 = x0 // tile, y0 // tile
    nx = x1 // tile - tx0 + 1
    counts = nx * (y1 // tile - ty0 + 1)
    rank = torch.repeat_interleave(torch.arange(gauss.shape[0], device=gauss.device), counts)
    first = torch.cumsum(counts, 0) - counts
    k = torch.arange(rank.shape[0], device=gauss.device) - first[rank]
    tile_id = (ty0[rank] + k // nx[rank]) * tiles_x + tx0[rank] + k % nx[rank]
    # Sort by tile, then by depth rank (the rank order is already front to back).
    key = tile_id * max(1, gauss.shape[0]) + rank
    perm = torch.sort(key).indices
    return tile_id[perm], gauss[rank[perm]]


def rasterize(projected: Projected, width: int, height: int, colors=None, mask_ids=None, mask_features=None,
              tile: int = 16, budget: int = 1 << 22) -> CompositeResult:
    """Same contract as :func:`pairgs_ros.raster.numba_backend.rasterize`, on the projection's device.

    ``colors`` (N, 3), ``mask_ids`` (H, W) and ``mask_features`` (M, D) are tensors on that
    device; the result is copied to the host.
    """
    xy, conic, opacity = projected.xy, projected.conic, projected.opacity
    order = depth_order(projected)
    bounds = footprint_bounds(projected, width, height)
    device = xy.device
    n = xy.shape[0]
    x0, x1, y0, y1 = bounds
    tile_of_pair, gauss_of_pair = _tile_pairs(order, bounds, width, tile)
    tiles_x, tiles_y = (width + tile - 1) // tile, (height + tile - 1) // tile
    n_tiles = tiles_x * tiles_y
    per_tile = torch.bincount(tile_of_pair, minlength=n_tiles)
    tile_first = torch.cumsum(per_tile, 0) - per_tile
    n_feat = 0 if mask_ids is None else mask_features.shape[1]

    weight = torch.zeros(n, dtype=torch.float32, device=device)
    max_w = torch.zeros(n, dtype=torch.float32, device=device)
    tile_maxima = []  # per chunk: (Gaussian, its largest weight in the tile, that pixel)
    feature_sum = torch.zeros((n, n_feat), dtype=torch.float32, device=device) if n_feat else None
    feature_w = torch.zeros(n, dtype=torch.float32, device=device) if n_feat else None
    id_map = torch.full((height * width,), -1, dtype=torch.int64, device=device)
    alpha_map = torch.zeros(height * width, dtype=torch.float32, device=device)
    rgb = torch.zeros((height * width, 3), dtype=torch.float32, device=device) if colors is not None else None
    flat_mask = mask_ids.reshape(-1).to(torch.int64) if n_feat else None
    evaluations = footprint_pairs = 0

    local = torch.arange(tile * tile, device=device)
    occupied = torch.nonzero(per_tile).flatten()
    # Longest lists first: a chunk is sized by its first (longest) tile and similar lengths share it.
    occupied = occupied[torch.argsort(per_tile[occupied], descending=True)]
    start = 0
    while start < occupied.shape[0]:
        longest = int(per_tile[occupied[start]])
        size = max(1, budget // (tile * tile * max(1, longest)))
        chunk = occupied[start:start + size]
        start += size
        length = int(per_tile[chunk].max())
        slot = torch.arange(length, device=device)
        in_list = slot[None, :] < per_tile[chunk][:, None]  # (C, L)
        pair = torch.where(in_list, tile_first[chunk][:, None] + slot[None, :], torch.zeros_like(slot)[None, :])
        g = torch.where(in_list, gauss_of_pair[pair], torch.zeros_like(pair))  # (C, L)
        px = (chunk % tiles_x)[:, None] * tile + local[None, :] % tile  # (C, P)
        py = (chunk // tiles_x)[:, None] * tile + local[None, :] // tile
        pixel_ok = (px < width) & (py < height)
        inside = (in_list[:, None, :] & pixel_ok[:, :, None]
                  & (px[:, :, None] >= x0[g][:, None, :]) & (px[:, :, None] <= x1[g][:, None, :])
                  & (py[:, :, None] >= y0[g][:, None, :]) & (py[:, :, None] <= y1[g][:, None, :]))
        dx = px[:, :, None].to(torch.float32) + 0.5 - xy[g, 0][:, None, :]
        dy = py[:, :, None].to(torch.float32) + 0.5 - xy[g, 1][:, None, :]
        power = -0.5 * (conic[g, 0][:, None, :] * dx * dx + conic[g, 2][:, None, :] * dy * dy) \
            - conic[g, 1][:, None, :] * dx * dy
        alpha = torch.clamp(opacity[g][:, None, :] * torch.exp(power), max=ALPHA_MAX)
        alpha = torch.where(inside & (power <= 0) & (alpha >= ALPHA_MIN), alpha, torch.zeros_like(alpha))
        t_after = torch.cumprod(1.0 - alpha, dim=2)
        composited = (alpha > 0) & (t_after >= T_MIN)  # T only falls: past the stop nothing composites
        t_before = torch.cat([torch.ones_like(t_after[:, :, :1]), t_after[:, :, :-1]], dim=2)
        w = torch.where(composited, alpha * t_before, torch.zeros_like(alpha))  # (C, P, L)
        # Evaluations as the splatting back end counts them: footprint pixels not yet stopped.
        stopped_before = torch.cumsum((alpha > 0) & (t_after < T_MIN), dim=2) - ((alpha > 0) & (t_after < T_MIN)).to(torch.int64)
        evaluations += int((inside & (stopped_before == 0)).sum())
        footprint_pairs += int(inside.sum())

        flat_px = (py * width + px).clamp(max=height * width - 1)  # (C, P)
        pix_sel = pixel_ok.flatten()
        best_w, best_slot = w.max(dim=2)
        best_g = torch.gather(g, 1, best_slot)
        id_map[flat_px.flatten()[pix_sel]] = torch.where(best_w > 0, best_g, torch.full_like(best_g, -1)).flatten()[pix_sel]
        transmittance = torch.prod(torch.where(composited, 1.0 - alpha, torch.ones_like(alpha)), dim=2)
        alpha_map[flat_px.flatten()[pix_sel]] = (1.0 - transmittance).flatten()[pix_sel]
        if rgb is not None:
            rgb[flat_px.flatten()[pix_sel]] = torch.einsum("cpl,cld->cpd", w, colors[g]).reshape(-1, 3)[pix_sel]

        sel = in_list.flatten()
        g_sel = g.flatten()[sel]
        weight.index_add_(0, g_sel, w.sum(dim=1).flatten()[sel])
        tile_max_w, tile_max_p = w.max(dim=1)  # first maximum: the lowest pixel of the tile
        tile_max_px = torch.gather(flat_px, 1, tile_max_p)
        tile_maxima.append((g_sel, tile_max_w.flatten()[sel], tile_max_px.flatten()[sel]))
        max_w.scatter_reduce_(0, g_sel, tile_max_w.flatten()[sel], reduce="amax")
        if n_feat:
            mask = flat_mask[flat_px]  # (C, P)
            has = (mask >= 0) & pixel_ok
            pf = mask_features[mask.clamp(min=0)] * has[..., None]  # (C, P, D)
            wv = w * has[..., None]
            feature_sum.index_add_(0, g_sel, torch.einsum("cpl,cpd->cld", w, pf).reshape(-1, n_feat)[sel])
            feature_w.index_add_(0, g_sel, wv.sum(dim=1).flatten()[sel])

    # max_px: among a Gaussian's tiles holding its maximum weight, the lowest pixel index.
    max_px = torch.full((n,), height * width, dtype=torch.int64, device=device)
    for g_sel, tile_w, tile_px in tile_maxima:
        hit = (tile_w == max_w[g_sel]) & (tile_w > 0)
        max_px.scatter_reduce_(0, g_sel[hit], tile_px[hit], reduce="amin")
    max_px = torch.where(max_px == height * width, torch.full_like(max_px, -1), max_px)
    optional = lambda t: None if t is None else as_numpy(t)  # noqa: E731
    return CompositeResult(weight=as_numpy(weight), center_px=as_numpy(projected.center_px), max_px=as_numpy(max_px),
                           id_map=as_numpy(id_map.reshape(height, width)),
                           alpha=as_numpy(alpha_map.reshape(height, width)),
                           rgb=None if rgb is None else as_numpy(rgb.reshape(height, width, 3)),
                           feature_sum=optional(feature_sum), feature_weight=optional(feature_w),
                           evaluations=evaluations, footprint_pairs=footprint_pairs)
