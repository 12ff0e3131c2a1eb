"""The splat formats PairGS reads: one table, :data:`FORMATS`, that detection, reading, scene
discovery, input hashing, the CLI help and ``docs/formats.md`` (checked by a test) all follow.

Adding a format is one :class:`SplatFormat` entry here plus its reader module (a function
``path -> GaussianScene``), and a row in ``docs/formats.md``'s table; a sniff that is more
than magic bytes (:func:`.sniff.starts_with`) goes beside the others in :mod:`.sniff`. The table is read when
used (``registry.FORMATS``), never copied at import, so every caller sees the same formats.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import import_module
from typing import Callable, List, Optional, Tuple

from ...errors import PairGSError, PathLike
from . import sniff
from .sniff import SOG_META, Probe


def lazy(module: str, function: str) -> Callable:
    """``function`` of ``module`` (relative to this package), imported on its first call: detecting
    a format or listing its files loads no reader."""

    def call(*args, **kwargs):
        return getattr(import_module(module, __package__), function)(*args, **kwargs)

    return call


def _the_file(path: str) -> List[str]:
    return [path]


@dataclass(frozen=True)
class SplatFormat:
    """One splat file format.

    Attributes
    ----------
    name : str
        Short name: what :func:`detect_format` returns.
    label : str
        What it is, for messages and documentation.
    suffixes : tuple of str
        File endings, preferred first. Scene discovery looks for them; a format without
        ``sniff`` is known by them alone.
    read : callable (path, **options) -> GaussianScene
        The reader, usually :func:`lazy` so that its module loads on the first read.
    sniff : callable (Probe) -> bool, or None
        Whether a file (or folder) holds this format, from its content; ``None`` for a format
        without a header (known by its suffix, and only when no format's sniff claims the file).
    fallback : bool
        Sniffed after every other format: it takes the files of its kind that the more specific
        layouts left (a PLY that is neither compressed nor nerfstudio's is a plain 3DGS PLY).
    options : tuple of str
        The keyword options of :func:`~pairgs_ros.io.gaussians.read_gaussians` its reader takes.
    files : callable (path) -> list of str
        The files it is read from, in a fixed order (for hashing a scene's inputs).
    index : str or None
        For a format that may be a folder: the file that makes a folder one (``sniff`` accepts
        the folder), which discovery also finds at a scene's root.
    names : tuple of str
        Well-known file names of this format at a scene's root, looked for before any suffix.
    """

    name: str
    label: str
    suffixes: Tuple[str, ...]
    read: Callable
    sniff: Optional[Callable[[Probe], bool]] = None
    fallback: bool = False
    options: Tuple[str, ...] = ()
    files: Callable[[str], List[str]] = _the_file
    index: Optional[str] = None
    names: Tuple[str, ...] = ()


#: every format read, in order of preference: discovery tries their suffixes in this order
#: (lossless PLY first), detection sniffs in it (fallbacks last), docs/formats.md lists it
FORMATS: Tuple[SplatFormat, ...] = (
    SplatFormat("ply", "INRIA 3DGS PLY", (".ply",), lazy("..scene", "read_ply"), sniff.is_plain_ply,
                fallback=True, names=("point_cloud.ply", "splat.ply")),
    SplatFormat("compressed-ply", "SuperSplat/PlayCanvas compressed PLY", (".compressed.ply",),
                lazy(".compressed_ply", "read_compressed_ply"), sniff.is_compressed_ply),
    SplatFormat("nerfstudio-ply", "nerfstudio PLY export (red/green/blue colours)", (".ply",),
                lazy("..scene", "read_ply"), sniff.is_nerfstudio_ply),
    SplatFormat("sog", "PlayCanvas SOG", (".sog",), lazy(".sog", "read_sog"), sniff.is_sog,
                files=lazy(".sog", "sog_files"), index=SOG_META),
    SplatFormat("spz", "Niantic SPZ", (".spz",), lazy(".spz", "read_spz"), sniff.starts_with(b"NGSP", b"\x1f\x8b"),
                options=("spz_axes",)),
    SplatFormat("splat", "antimatter15 .splat", (".splat",), lazy(".splat", "read_splat")),
)


def splat_format(name: str) -> SplatFormat:
    """The entry of :data:`FORMATS` called ``name``; KeyError for none."""
    for entry in FORMATS:
        if entry.name == name:
            return entry
    raise KeyError(name)


def splat_suffixes() -> Tuple[str, ...]:
    """Every format's file endings, once each, preferred first."""
    return tuple(dict.fromkeys(suffix for entry in FORMATS for suffix in entry.suffixes))


def describe_inputs() -> str:
    """The splat inputs read, for help texts and errors: ``a .ply, … or .splat file, or a
    PlayCanvas SOG folder or its meta.json``."""
    suffixes = splat_suffixes()
    files = ", ".join(suffixes[:-1]) + (" or " if len(suffixes) > 1 else "") + suffixes[-1]
    folders = [f"a {entry.label} folder or its {entry.index}" for entry in FORMATS if entry.index]
    return f"a {files} file" + "".join(f", or {folder}" for folder in folders)


def find_format(path: PathLike) -> Optional[str]:
    """The short name of the format of ``path``, or ``None`` when none claims it.

    Content wins over the name: each format's ``sniff`` in table order (fallbacks last), then
    a format without a header by its suffix. PairGSError for a file that cannot be read.
    """
    probe = Probe(path)
    probe.head  # a missing or unreadable file is reported as such, before any format looks at it
    for entry in sorted((entry for entry in FORMATS if entry.sniff), key=lambda entry: entry.fallback):
        if entry.sniff(probe):
            return entry.name
    if not probe.is_dir:
        for entry in FORMATS:
            if entry.sniff is None and probe.name.lower().endswith(entry.suffixes):
                return entry.name
    return None


def detect_format(path: PathLike) -> str:
    """The format of ``path`` (see :func:`find_format`): a short name of :data:`FORMATS`;
    PairGSError when none fits."""
    path = os.fspath(path)
    kind = find_format(path)
    if kind is not None:
        return kind
    if os.path.isdir(path):
        folders = " or ".join(f"{entry.label} ({entry.index} and its files)" for entry in FORMATS if entry.index)
        raise PairGSError(f"a folder is a splat only as {folders}; none here", path)
    raise PairGSError(f"unknown splat file format (expected {describe_inputs()})", path)
