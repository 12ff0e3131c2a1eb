"""antimatter15 ``.splat``: 32 bytes per splat, no header (the layout of antimatter15/splat's
``convert.py`` and viewer; PlayCanvas splat-transform reads the same).

Per splat, little-endian: position 3 × float32, scale 3 × float32 (linear, not log), colour
RGBA 4 × uint8, rotation 4 × uint8 (w, x, y, z).

Quantisation undone here:

* colour: 8 bits per channel of ``SH_C0 * f_dc + 0.5`` clipped to [0, 1]: read at b / 255
  (writers truncate, so the stored colour lies within one step below);
* opacity (A): 8 bits, linear in [0, 1] (0 and 255 are read half a step inside, see
  :func:`.common.opacity_logits`);
* rotation: 8 bits per component of the unit quaternion, ``(b - 128) / 128``; re-normalised.

Positions and scales are exact float32 (scales become log scales). Lost: all SH beyond the DC
colour (the file is SH degree 0), colours outside [0, 1], normals. Splats with a scale ≤ 0
have no log scale and are dropped with the other unusable ones (counted in one warning).
"""

from __future__ import annotations

import os

import numpy as np

from ...errors import PairGSError, PathLike
from ..scene import SH_C0, GaussianScene, scene_from_parameters
from .common import opacity_logits, read_bytes

RECORD = np.dtype([("position", "<f4", 3), ("scale", "<f4", 3), ("rgba", "u1", 4), ("rotation", "u1", 4)])


def read_splat(path: PathLike) -> GaussianScene:
    """Read an antimatter15 ``.splat`` file (SH degree 0)."""
    path = os.fspath(path)
    data = read_bytes(path)
    if len(data) == 0:
        raise PairGSError("zero splats (empty file)", path)
    if len(data) % RECORD.itemsize:
        raise PairGSError(f"{len(data)} bytes is not a whole number of {RECORD.itemsize}-byte splats "
                          "(truncated, or not a .splat file)", path)
    records = np.frombuffer(data, dtype=RECORD)
    scales = records["scale"].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_scales = np.where(scales > 0, np.log(scales), np.nan)
    rgba = records["rgba"] / 255.0
    quats = (records["rotation"].astype(np.float64) - 128.0) / 128.0
    f_dc = (rgba[:, :3] - 0.5) / SH_C0
    return scene_from_parameters(path, records["position"], quats, log_scales,
                                 opacity_logits(rgba[:, 3]), f_dc[:, None, :])
