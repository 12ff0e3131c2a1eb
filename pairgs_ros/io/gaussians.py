"""Reading a scene's Gaussians from whichever splat file format it is stored in."""

from __future__ import annotations

from ..errors import PathLike
from .scene import GaussianScene, read_ply


def read_gaussians(path: PathLike) -> GaussianScene:
    """The Gaussians of a splat file (INRIA 3DGS PLY)."""
    return read_ply(path)
