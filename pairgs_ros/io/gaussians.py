"""Reading a scene's Gaussians from whichever splat file format it is stored in.

Formats (short names as :func:`detect_format` returns them; readers in :mod:`.formats`):

========================  ==========================================================
``ply``                   INRIA 3DGS PLY (:func:`.scene.read_ply`)
``nerfstudio-ply``        nerfstudio's PLY export with ``red, green, blue`` colours
``compressed-ply``        SuperSplat / PlayCanvas ``*.compressed.ply``
``sog``                   PlayCanvas SOG: a folder with ``meta.json``, or a ``.sog`` bundle
``spz``                   Niantic ``.spz``, versions 2–4
``splat``                 antimatter15 ``.splat``
========================  ==========================================================
"""

from __future__ import annotations

import json
import os
from typing import List, Optional

from ..errors import PathLike
from .formats.detect import FORMAT_NAMES, detect_format
from .scene import GaussianScene, read_ply

__all__ = ["FORMAT_NAMES", "detect_format", "read_gaussians", "gaussian_files"]


def read_gaussians(path: PathLike, spz_axes: Optional[str] = None) -> GaussianScene:
    """The Gaussians of a splat file or SOG folder, in any format :data:`FORMAT_NAMES` lists.

    The format is told by content (see :func:`detect_format`). Results use the stored-parameter
    convention of :class:`~.scene.GaussianScene` (log scales, opacity logits, SH with the DC term
    in ``sh[:, 0]``, quaternions w, x, y, z), with the format's SH degree where it has one.
    ``spz_axes`` is the axes a ``.spz`` was written in (see :func:`.formats.spz.read_spz`).
    """
    path = os.fspath(path)
    kind = detect_format(path)
    if kind in ("ply", "nerfstudio-ply"):
        return read_ply(path)
    if kind == "compressed-ply":
        from .formats.compressed_ply import read_compressed_ply

        return read_compressed_ply(path)
    if kind == "sog":
        from .formats.sog import read_sog

        return read_sog(path)
    if kind == "spz":
        from .formats.spz import read_spz

        return read_spz(path, stored_axes=spz_axes)
    from .formats.splat import read_splat

    return read_splat(path)


def gaussian_files(path: PathLike) -> List[str]:
    """The files a splat is read from, in a fixed order: a SOG folder's (or ``meta.json``'s)
    meta file and the planes it names, else the file itself. For hashing a scene's inputs."""
    path = os.fspath(path)
    meta_path = os.path.join(path, "meta.json") if os.path.isdir(path) else path
    if not meta_path.endswith(".json"):
        return [path]
    try:
        with open(meta_path, "r", encoding="utf-8") as handle:
            meta = json.load(handle)
    except (OSError, ValueError, RecursionError):
        return [meta_path]  # unreadable: reading the splat reports what is wrong
    entries = meta.values() if isinstance(meta, dict) else ()
    names = {name for entry in entries if isinstance(entry, dict) and isinstance(entry.get("files"), list)
             for name in entry["files"] if isinstance(name, str) and name and os.path.basename(name) == name}
    folder = os.path.dirname(meta_path)
    planes = [os.path.join(folder, name) for name in sorted(names)]
    return [meta_path] + [plane for plane in planes if os.path.isfile(plane)]
