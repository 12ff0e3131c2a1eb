"""Which splat format a file or folder holds, from its first bytes (its name only for ``.splat``).

``detect_format`` returns one of :data:`FORMAT_NAMES`' keys. Content wins over the name: a
``.spz`` that is really a PLY is a PLY. A ``.splat`` file has no header at all, so it is known
by its extension alone.
"""

from __future__ import annotations

import json
import os
from typing import Dict, List, Optional

from ...errors import PairGSError, PathLike

#: short name -> what it is, for messages and documentation
FORMAT_NAMES = {
    "ply": "INRIA 3DGS PLY",
    "nerfstudio-ply": "nerfstudio PLY export (red/green/blue colours)",
    "compressed-ply": "SuperSplat/PlayCanvas compressed PLY",
    "sog": "PlayCanvas SOG",
    "spz": "Niantic SPZ",
    "splat": "antimatter15 .splat",
}

#: the longest PLY header read to classify a PLY (real headers are a few KiB)
_MAX_PLY_HEADER = 1 << 20

_PACKED = ("packed_position", "packed_rotation", "packed_scale", "packed_color")


def read_ply_header(path: str) -> Dict[str, List[str]]:
    """Element name -> its property names, from a PLY header (the data is not read).

    Written here rather than with plyfile, whose reader parses the whole file: this only has to
    tell layouts apart, and ``read_gaussians`` then reads the file once with plyfile.
    """
    with open(path, "rb") as handle:
        head = handle.read(_MAX_PLY_HEADER)
    end = head.find(b"end_header")
    if end < 0:
        raise PairGSError("not a readable PLY file (no end_header in its first MiB)", path)
    elements: Dict[str, List[str]] = {}
    current: Optional[List[str]] = None
    for line in head[:end].decode("ascii", errors="replace").splitlines():
        fields = line.split()
        if len(fields) >= 2 and fields[0] == "element":
            current = elements.setdefault(fields[1], [])
        elif len(fields) >= 3 and fields[0] == "property" and current is not None:
            current.append(fields[-1])
    return elements


def ply_format(elements: Dict[str, List[str]]) -> Optional[str]:
    """``compressed-ply``, ``nerfstudio-ply`` or ``ply`` for a PLY's elements and properties;
    ``None`` when it has no ``vertex`` element (not a splat PLY at all)."""
    vertex = elements.get("vertex")
    if vertex is None:
        return None
    if "chunk" in elements and all(name in vertex for name in _PACKED):
        return "compressed-ply"
    if "f_dc_0" not in vertex and all(name in vertex for name in ("red", "green", "blue")):
        return "nerfstudio-ply"
    return "ply"


def is_sog_meta(path: str) -> bool:
    """Whether ``path`` is a SOG ``meta.json`` (a JSON object with ``means`` and ``quats``)."""
    try:
        if os.path.getsize(path) > (64 << 20):
            return False
        with open(path, "r", encoding="utf-8") as handle:
            meta = json.load(handle)
    except (OSError, ValueError, RecursionError):  # reading it as a splat or cameras says why
        return False
    return isinstance(meta, dict) and "means" in meta and "quats" in meta


def detect_format(path: PathLike) -> str:
    """The splat format of ``path``: a key of :data:`FORMAT_NAMES`; PairGSError when none fits.

    A folder is SOG when it holds a SOG ``meta.json``; a file by its magic bytes: ``ply`` (then
    its header tells the PLY layouts apart), ``PK`` (a ``.sog`` zip bundle), ``NGSP`` or gzip
    (SPZ); a ``meta.json`` is SOG when it describes SOG planes; ``.splat`` by its extension.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        if is_sog_meta(os.path.join(path, "meta.json")):
            return "sog"
        raise PairGSError("a folder is a splat only as SOG (meta.json with WebP planes); none here", path)
    try:
        with open(path, "rb") as handle:
            magic = handle.read(4)
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except OSError as exc:
        raise PairGSError(f"cannot read ({exc.strerror or exc})", path) from None
    if magic.startswith(b"ply"):
        layout = ply_format(read_ply_header(path))
        if layout is None:
            raise PairGSError("PLY file without a 'vertex' element is not a splat", path)
        return layout
    if magic == b"PK\x03\x04":
        return "sog"
    if magic == b"NGSP" or magic.startswith(b"\x1f\x8b"):
        return "spz"
    if os.path.basename(path) == "meta.json" and is_sog_meta(path):
        return "sog"
    if path.lower().endswith(".splat"):
        return "splat"
    raise PairGSError("unknown splat file format (expected a .ply, .compressed.ply, .sog or SOG "
                      "meta.json, .spz or .splat)", path)
