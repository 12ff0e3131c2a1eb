"""SuperSplat / PlayCanvas compressed PLY (``*.compressed.ply``).

Layout: a ``chunk`` element (one row per 256 splats, in file order) of float32 bounds, a
``vertex`` element of four packed uint32 per splat, and optionally an ``sh`` element of uint8
``f_rest_*`` (9, 24 or 45: SH degree 1–3). The bit layouts are those of PlayCanvas's reference
reader (playcanvas/engine ``gsplat-compressed-data.js``; splat-transform ``decompress-ply.ts``).

Quantisation undone here, per splat, within its chunk's bounds:

* position: 11, 10, 11 bits (x, y, z) across the chunk's [min, max] box: error ≤ half a step,
  (max - min) / 2047 / 2 on x and z, / 1023 / 2 on y;
* log scale: 11, 10, 11 bits across the chunk's [min_scale, max_scale] (writers clamp these
  to [-20, 20]);
* colour: 8 bits per channel across the chunk's [min_rgb, max_rgb] (a 12-property chunk
  has no colour bounds: the bytes are colour in [0, 1]); stored as ``SH_C0 * f_dc + 0.5``;
* opacity: 8 bits, linear in [0, 1] (0 and 255 are read half a step inside, see
  :func:`.common.opacity_logits`);
* rotation: "smallest three": 2 bits name the largest of (w, x, y, z), the other three are
  10 bits each in [-1/√2, 1/√2]; the largest is rebuilt from unit length;
* SH rest (``sh`` element): 8 bits in [-4, 4], read at the centre of each byte's bucket
  ((b + 0.5) / 256; 0 and 255 are the clamped ends -4 and 4).

Lost: anything finer than those steps, SH coefficients beyond ±4, normals; splats are in
whatever order the writer chose (writers sort them along a Morton curve).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ...errors import PairGSError, PathLike
from ..scene import SH_C0, GaussianScene, read_ply_data, scene_from_parameters, sh_degree_from_coeffs
from .common import opacity_logits

CHUNK_SIZE = 256
_BOUNDS = ("min_x", "min_y", "min_z", "max_x", "max_y", "max_z",
           "min_scale_x", "min_scale_y", "min_scale_z", "max_scale_x", "max_scale_y", "max_scale_z")
_COLOUR_BOUNDS = ("min_r", "min_g", "min_b", "max_r", "max_g", "max_b")
_PACKED = ("packed_position", "packed_rotation", "packed_scale", "packed_color")
#: SH value of each stored byte: its bucket's centre in [-4, 4], the end bytes at the ends
_SH_VALUES = ((np.r_[0.0, (np.arange(1, 255) + 0.5) / 256.0, 1.0] - 0.5) * 8.0).astype(np.float32)


def _unorm(packed: np.ndarray, shift: int, bits: int) -> np.ndarray:
    top = (1 << bits) - 1
    return ((packed >> np.uint32(shift)) & np.uint32(top)).astype(np.float64) / top


def _lerp_11_10_11(packed: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(N, 3) values of 11/10/11-bit fractions between per-splat bounds (N, 3)."""
    t = np.stack([_unorm(packed, 21, 11), _unorm(packed, 11, 10), _unorm(packed, 0, 11)], axis=1)
    return low * (1.0 - t) + high * t


def _smallest_three(packed: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions in PLY order (rot_0..rot_3 = w, x, y, z) from 2+10+10+10 bits."""
    largest = (packed >> np.uint32(30)).astype(np.int64)
    small = np.stack([(_unorm(packed, s, 10) - 0.5) * math.sqrt(2.0) for s in (20, 10, 0)], axis=1)
    rebuilt = np.sqrt(np.maximum(0.0, 1.0 - (small ** 2).sum(axis=1)))
    quats = np.empty((len(packed), 4))
    for index in range(4):
        rows = largest == index
        others = [i for i in range(4) if i != index]
        quats[np.ix_(rows, others)] = small[rows]
        quats[rows, index] = rebuilt[rows]
    return quats


def _columns(element, names, kind: str, itemsize: int, path: str) -> np.ndarray:
    """(N, len(names)) of an element's properties, each of the given dtype kind and size."""
    have = {prop.name for prop in element.properties}
    missing = [name for name in names if name not in have]
    if missing:
        raise PairGSError(f"compressed PLY '{element.name}' element lacks {', '.join(missing)}", path)
    data = element.data
    for name in names:
        if data.dtype[name].kind != kind or data.dtype[name].itemsize != itemsize:
            raise PairGSError(f"compressed PLY property {element.name}.{name} is {data.dtype[name]}, "
                              f"expected {kind}{itemsize}", path)
    return np.stack([np.asarray(data[name]) for name in names], axis=1)


def read_compressed_ply(path: PathLike) -> GaussianScene:
    """Read a SuperSplat / PlayCanvas compressed PLY (SH degree kept, 0–3)."""
    path = os.fspath(path)
    ply = read_ply_data(path)
    elements = {element.name: element for element in ply.elements}
    if "chunk" not in elements or "vertex" not in elements:
        raise PairGSError("not a compressed PLY (needs 'chunk' and 'vertex' elements)", path)
    chunk, vertex = elements["chunk"], elements["vertex"]
    n = vertex.count
    if n == 0:
        raise PairGSError("zero splats", path)
    if chunk.count != math.ceil(n / CHUNK_SIZE):
        raise PairGSError(f"{chunk.count} chunks for {n} splats, expected {math.ceil(n / CHUNK_SIZE)} "
                          f"(one per {CHUNK_SIZE})", path)
    bounds = _columns(chunk, _BOUNDS, "f", 4, path).astype(np.float64)
    has_colour = any(prop.name in _COLOUR_BOUNDS for prop in chunk.properties)
    colour_bounds = _columns(chunk, _COLOUR_BOUNDS, "f", 4, path).astype(np.float64) if has_colour else None
    packed = _columns(vertex, _PACKED, "u", 4, path).astype(np.uint32)
    if not np.isfinite(bounds).all() or (colour_bounds is not None and not np.isfinite(colour_bounds).all()):
        raise PairGSError("chunk bounds contain NaN or inf", path)

    per_splat = np.arange(n) // CHUNK_SIZE
    b = bounds[per_splat]
    means = _lerp_11_10_11(packed[:, 0], b[:, 0:3], b[:, 3:6])
    log_scales = _lerp_11_10_11(packed[:, 2], b[:, 6:9], b[:, 9:12])
    quats = _smallest_three(packed[:, 1])
    colour = np.stack([_unorm(packed[:, 3], s, 8) for s in (24, 16, 8)], axis=1)
    if colour_bounds is not None:
        c = colour_bounds[per_splat]
        colour = c[:, 0:3] * (1.0 - colour) + c[:, 3:6] * colour
    logits = opacity_logits(_unorm(packed[:, 3], 0, 8))

    rest = np.zeros((n, 0, 3))
    if "sh" in elements:
        sh_element = elements["sh"]
        count = len(sh_element.properties)
        try:
            degree = sh_degree_from_coeffs(count // 3 + 1)
        except ValueError:
            degree = 0
        if count % 3 or degree == 0 or sh_element.count != n:
            raise PairGSError(f"'sh' element has {count} properties for {sh_element.count} splats, expected "
                              f"9, 24 or 45 for {n}", path)
        raw = _columns(sh_element, [f"f_rest_{i}" for i in range(count)], "u", 1, path)
        rest = _SH_VALUES[raw].reshape(n, 3, count // 3).transpose(0, 2, 1)
    sh = np.concatenate([((colour - 0.5) / SH_C0)[:, None, :], rest], axis=1)
    return scene_from_parameters(path, means, quats, log_scales, logits, sh)
