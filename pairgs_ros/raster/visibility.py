"""PairGS-Fast's view statistics without compositing: a depth test of each Gaussian's centre.

PairGS-Fast needs of a view only whether each Gaussian's centre is visible, a weight ω_iv and the
mask at the centre, so instead of blending every pixel it

1. projects the Gaussians (the compositing contract's projection, :func:`.conventions.project_cpu`);
2. draws the *opaque cores* (where α ≥ 1/2, i.e. ``q ≤ 2·ln(2·o)`` for a Gaussian of opacity
   ``o ≥ 1/2``) into a depth buffer of a grid of cells (the camera's pixels or fewer): each
   cell keeps the nearest core covering the cell's centre (or holding the core's own centre), by the depth of the core's
   back, ``z + DEPTH_SLACK·σ_z`` (σ_z the Gaussian's standard deviation along the camera axis);
3. calls a Gaussian visible when its centre is in the image and its front,
   ``z − DEPTH_SLACK·σ_z``, lies before the back of the nearest core over its centre's cell:
   Gaussians of one surface overlap in depth by about their thickness and all pass, those
   behind an opaque surface fail;
4. weighs a visible Gaussian by its footprint mass, ω_iv = min(o, 0.99)·2π·√det Σ' (the sum of
   its α over the pixels with transmittance 1, in full-resolution pixels), and an invisible one
   by 0; the weights are thus larger than the compositing's (about 2.4 times per Gaussian on the
   toy scene), which the later stages only compare with each other.

The ID map is the buffer's nearest core per cell (−1 where none). The visible centre is taken
for the max-weight pixel, so the mask indices are the centre's (PA's relation codes are those of
the centre-index-only ablation, and no Gaussian straddling two masks is NOISE). The test reads
one cell per Gaussian and the cores write a few cells each: a view costs about four projections
(the buffer about two and a half, docs/performance.md). The compositing's transmittance is not
modelled: a visible Gaussian behind semi-transparent ones keeps its full weight, and a surface
of only faint Gaussians (opacity < 1/2; 38 % of one real capture's Gaussians) occludes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..io.cameras.camera import Camera
from .conventions import ALPHA_MAX, ALPHA_MIN, DEFAULT_NEAR, PreparedScene, project_cpu

#: a Gaussian's depth extent, in standard deviations along the camera axis, each side of its centre
DEPTH_SLACK = 2.0
#: α at and above which a Gaussian's footprint occludes (its core)
CORE_ALPHA = 0.5
#: Gaussians per block dealt to the threads in turn
_BLOCK = 1024


@dataclass(frozen=True)
class Visibility:
    """One view's centre visibility.

    Attributes
    ----------
    weight : (N,) float32
        ω_iv: the footprint mass of a visible Gaussian, 0 for the others.
    center_px : (N,) int64
        Flat index y·W + x of the projected centre at the camera's resolution; −1 behind the
        near plane or outside.
    id_map : (H_g, W_g) int32
        Per cell of the depth buffer the Gaussian of the nearest core (−1 none).
    core_cells : int
        Cells the cores were tested against (the work of the buffer).
    """

    weight: np.ndarray
    center_px: np.ndarray
    id_map: np.ndarray
    core_cells: int


@numba.njit(inline="always")
def _sigma_z(cov3d, i, r):
    """Standard deviation of Gaussian i along the unit row r of the camera rotation (its axis)."""
    s = (r[0] * r[0] * cov3d[i, 0] + r[1] * r[1] * cov3d[i, 3] + r[2] * r[2] * cov3d[i, 5]
         + 2.0 * (r[0] * r[1] * cov3d[i, 1] + r[0] * r[2] * cov3d[i, 2] + r[1] * r[2] * cov3d[i, 4]))
    return np.sqrt(max(s, np.float32(0.0)))


@numba.njit(parallel=True, cache=True)
def _core_buffer(splat, bounds, depth, cov3d, axis, width, height, grid_w, grid_h, n_chunks, slack, core_alpha):
    """Per chunk its own nearest-core buffer, then the minimum over chunks by (back depth,
    index), which no order of the chunks changes. Chunk c takes the blocks of
    :data:`_BLOCK` Gaussians c, c + n_chunks, ...: the Gaussians one view sees crowd into
    parts of a scene's order, which one contiguous share would hand to one thread. Returns (back (H_g, W_g),
    index (H_g, W_g) int32, cells tested)."""
    n = splat.shape[0]
    f32 = np.float32
    # Cells per pixel and pixels per cell, in float32 like the projection.
    sx, sy = f32(grid_w / width), f32(grid_h / height)
    cw, ch = f32(width / grid_w), f32(height / grid_h)
    back = np.full((n_chunks, grid_h, grid_w), np.inf, np.float32)
    index = np.full((n_chunks, grid_h, grid_w), -1, np.int32)
    tested = np.zeros(n_chunks, np.int64)
    for c in numba.prange(n_chunks):
        count = 0
        for block in range(c, (n + _BLOCK - 1) // _BLOCK, n_chunks):
            for j in range(block * _BLOCK, min(n, (block + 1) * _BLOCK)):
                o = splat[j, 5]
                if o < core_alpha or bounds[j, 0] > bounds[j, 1]:
                    continue
                u, v, ca, cb, cc = splat[j, 0], splat[j, 1], splat[j, 2], splat[j, 3], splat[j, 4]
                reach = f32(2.0) * np.log(min(o, f32(ALPHA_MAX)) / core_alpha)
                det = ca * cc - cb * cb
                hx, hy = np.sqrt(reach * cc / det), np.sqrt(reach * ca / det)
                z = depth[j] + slack * _sigma_z(cov3d, j, axis)
                own_x, own_y = int(np.floor(u * sx)), int(np.floor(v * sy))
                gx0, gx1 = max(0, int(np.floor((u - hx) * sx))), min(grid_w - 1, int(np.floor((u + hx) * sx)))
                gy0, gy1 = max(0, int(np.floor((v - hy) * sy))), min(grid_h - 1, int(np.floor((v + hy) * sy)))
                count += max(0, gx1 - gx0 + 1) * max(0, gy1 - gy0 + 1)
                for gy in range(gy0, gy1 + 1):
                    dy = (f32(gy) + f32(0.5)) * ch - v
                    for gx in range(gx0, gx1 + 1):
                        if z >= back[c, gy, gx]:
                            continue
                        dx = (f32(gx) + f32(0.5)) * cw - u
                        inside = ca * dx * dx + cc * dy * dy + f32(2.0) * cb * dx * dy <= reach
                        if inside or (gx == own_x and gy == own_y):
                            back[c, gy, gx] = z
                            index[c, gy, gx] = j
        tested[c] = count
    nearest = back[0].copy()
    owner = index[0].copy()
    for gy in numba.prange(grid_h):
        for gx in range(grid_w):
            for c in range(1, n_chunks):
                z = back[c, gy, gx]
                if z < nearest[gy, gx] or (z == nearest[gy, gx] and 0 <= index[c, gy, gx] < owner[gy, gx]):
                    nearest[gy, gx] = z
                    owner[gy, gx] = index[c, gy, gx]
    return nearest, owner, tested.sum()


@numba.njit(parallel=True, cache=True)
def _centre_test(splat, bounds, depth, cov3d, axis, center_px, width, height, nearest, slack, weight):
    """weight (N,) float32 ← the footprint mass of each Gaussian whose front is before the
    nearest core's back in its centre's cell of ``nearest`` (H_g, W_g), else 0."""
    grid_h, grid_w = nearest.shape
    # cells per pixel in float32, as _core_buffer computes them: a centre reads its own core's cell
    sx, sy = np.float32(grid_w / width), np.float32(grid_h / height)
    for i in numba.prange(splat.shape[0]):
        weight[i] = 0.0
        o = splat[i, 5]
        if center_px[i] < 0 or o < ALPHA_MIN or bounds[i, 0] > bounds[i, 1]:
            continue
        gx = min(grid_w - 1, int(np.floor(splat[i, 0] * sx)))
        gy = min(grid_h - 1, int(np.floor(splat[i, 1] * sy)))
        if depth[i] - slack * _sigma_z(cov3d, i, axis) <= nearest[gy, gx]:
            det = splat[i, 2] * splat[i, 4] - splat[i, 3] * splat[i, 3]
            weight[i] = min(o, ALPHA_MAX) * 2.0 * np.pi / np.sqrt(det)


def centre_visibility(prepared: PreparedScene, camera: Camera, grid=None, near: float = DEFAULT_NEAR,
                      slack: float = DEPTH_SLACK) -> Visibility:
    """The visibility of every Gaussian's centre in ``camera`` against a depth buffer of its
    opaque cores at ``grid`` = (width, height) cells (see the module's docstring).

    Parameters
    ----------
    prepared : PreparedScene on the CPU
    camera : Camera
        Projected at its own resolution: ``center_px`` and the weights are in its pixels.
    grid : (int, int), optional
        The depth buffer's width and height (default the camera's); the ID map has this shape.
    slack : float
        A Gaussian's depth extent in standard deviations along the camera axis.
    """
    projected = project_cpu(prepared, camera, near)
    grid = grid or (camera.width, camera.height)
    cov3d = prepared.cov3d.numpy()
    axis = np.ascontiguousarray(camera.rotation[2], np.float32)
    f32 = np.float32
    nearest, owner, tested = _core_buffer(projected.splat, projected.bounds, projected.depth, cov3d, axis,
                                          camera.width, camera.height, int(grid[0]), int(grid[1]),
                                          numba.get_num_threads(), f32(slack), f32(CORE_ALPHA))
    weight = np.empty(len(prepared), np.float32)
    _centre_test(projected.splat, projected.bounds, projected.depth, cov3d, axis, projected.center_px,
                 camera.width, camera.height, nearest, f32(slack), weight)
    return Visibility(weight=weight, center_px=projected.center_px, id_map=owner, core_cells=int(tested))
