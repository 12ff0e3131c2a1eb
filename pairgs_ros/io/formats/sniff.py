"""Telling splat formats apart by content: a :class:`Probe` of a file or folder, and the tests
the formats in :mod:`.registry` sniff with.

A probe reads what the tests ask for at most once (the first bytes, a PLY header), however
many formats look at it; the tests are cheap and read no splat data.
"""

from __future__ import annotations

import json
import os
from functools import cached_property
from typing import Callable, Dict, List, Optional

from ...errors import PairGSError, PathLike

#: bytes read from the start of a file: room for any format's magic number
HEAD_BYTES = 64
#: the longest PLY header read to classify a PLY (real headers are a few KiB)
MAX_PLY_HEADER = 1 << 20
#: the file that makes a folder a SOG
SOG_META = "meta.json"
#: the largest SOG meta.json parsed while sniffing
_MAX_SOG_META = 64 << 20

_PACKED = ("packed_position", "packed_rotation", "packed_scale", "packed_color")


class Probe:
    """A file or folder whose splat format is being told, with what the tests read of it.

    Attributes
    ----------
    path : str
    name : str
        Its base name.
    is_dir : bool
    """

    def __init__(self, path: PathLike):
        self.path = os.fspath(path)
        self.name = os.path.basename(self.path)
        self.is_dir = os.path.isdir(self.path)

    @cached_property
    def head(self) -> bytes:
        """The first :data:`HEAD_BYTES` of a file (``b""`` for a folder); PairGSError when it
        cannot be read or is empty."""
        if self.is_dir:
            return b""
        try:
            with open(self.path, "rb") as handle:
                head = handle.read(HEAD_BYTES)
        except FileNotFoundError:
            raise PairGSError("no such file", self.path) from None
        except OSError as exc:
            raise PairGSError(f"cannot read ({exc.strerror or exc})", self.path) from None
        if not head:  # no format holds nothing; "unknown format" would send the user looking
            raise PairGSError("is empty (0 bytes): an interrupted copy or download?", self.path)
        return head

    @cached_property
    def ply_elements(self) -> Optional[Dict[str, List[str]]]:
        """Element name -> its property names from the header of a PLY; ``None`` for other files."""
        return read_ply_header(self.path) if self.head.startswith(b"ply") else None


def read_ply_header(path: str) -> Dict[str, List[str]]:
    """Element name -> its property names, from a PLY header (the data is not read).

    Written here rather than with plyfile, whose reader parses the whole file: this only has to
    tell layouts apart, and the reader then reads the file once with plyfile.
    """
    head = b""
    with open(path, "rb") as handle:
        while len(head) < MAX_PLY_HEADER:  # blocks: a header ends within the first KiBs
            block = handle.read(64 << 10)
            head += block
            if not block or b"end_header" in head:
                break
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


def starts_with(*magic: bytes) -> Callable[[Probe], bool]:
    """The test of a format known by its first bytes (any of ``magic``)."""
    return lambda probe: probe.head.startswith(magic)


def is_plain_ply(probe: Probe) -> bool:
    """A PLY with a ``vertex`` element (the catch-all of the PLY layouts); PairGSError for a PLY
    without one, which is no splat at all."""
    elements = probe.ply_elements
    if elements is not None and "vertex" not in elements:
        raise PairGSError("PLY file without a 'vertex' element is not a splat", probe.path)
    return elements is not None


def is_compressed_ply(probe: Probe) -> bool:
    """A PLY with a ``chunk`` element and packed vertices (SuperSplat's compressed PLY)."""
    elements = probe.ply_elements or {}
    return "chunk" in elements and all(name in elements.get("vertex", ()) for name in _PACKED)


def is_nerfstudio_ply(probe: Probe) -> bool:
    """A PLY whose vertices have ``red, green, blue`` instead of ``f_dc_*`` (nerfstudio's rgb export)."""
    vertex = (probe.ply_elements or {}).get("vertex")
    return vertex is not None and "f_dc_0" not in vertex and all(c in vertex for c in ("red", "green", "blue"))


def is_sog_meta(path: str) -> bool:
    """Whether ``path`` is a SOG ``meta.json`` (a JSON object with ``means`` and ``quats``)."""
    try:
        if os.path.getsize(path) > _MAX_SOG_META:
            return False
        with open(path, "r", encoding="utf-8") as handle:
            meta = json.load(handle)
    except (OSError, ValueError, RecursionError):  # reading it as a splat or cameras says why
        return False
    return isinstance(meta, dict) and "means" in meta and "quats" in meta


def is_sog(probe: Probe) -> bool:
    """A folder holding a SOG ``meta.json``, that ``meta.json``, or a zip (a ``.sog`` bundle)."""
    if probe.is_dir:
        return is_sog_meta(os.path.join(probe.path, SOG_META))
    return probe.head.startswith(b"PK\x03\x04") or (probe.name == SOG_META and is_sog_meta(probe.path))
