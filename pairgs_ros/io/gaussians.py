"""Reading a scene's Gaussians from whichever splat file format it is stored in.

The formats are the entries of :data:`.formats.registry.FORMATS` (``docs/formats.md`` lists
them); the format is told by content (:func:`detect_format`). A caller that already knows a
file's format passes it on, so the file is not sniffed again.
"""

from __future__ import annotations

import os
from typing import List, Optional

from ..errors import PathLike
from .formats import registry
from .formats.registry import detect_format
from .scene import GaussianScene

__all__ = ["detect_format", "read_gaussians", "gaussian_files"]


def read_gaussians(path: PathLike, format: Optional[str] = None, **options) -> GaussianScene:
    """The Gaussians of a splat file or SOG folder, in any format of the registry.

    Results use the stored-parameter convention of :class:`~.scene.GaussianScene` (log scales,
    opacity logits, SH with the DC term in ``sh[:, 0]``, quaternions w, x, y, z), with the
    format's SH degree where it has one.

    Parameters
    ----------
    path : str or path-like
    format : str, optional
        Its short name when already known (:func:`detect_format`); detected otherwise.
    **options
        Reader options, each passed to the formats that take it: ``spz_axes``, the axes a
        ``.spz`` was written in (see :func:`.formats.spz.read_spz`).
    """
    path = os.fspath(path)
    known = {option for entry in registry.FORMATS for option in entry.options}
    unknown = sorted(set(options) - known)
    if unknown:
        raise TypeError(f"read_gaussians() got unexpected option(s) {', '.join(unknown)}")
    entry = registry.splat_format(format or detect_format(path))
    return entry.read(path, **{name: options[name] for name in entry.options if name in options})


def gaussian_files(path: PathLike, format: Optional[str] = None) -> List[str]:
    """The files a splat is read from, in a fixed order (for hashing a scene's inputs): a SOG
    folder's meta file and the planes it names, else the file itself. ``format`` as in
    :func:`read_gaussians`."""
    path = os.fspath(path)
    return registry.splat_format(format or detect_format(path)).files(path)
