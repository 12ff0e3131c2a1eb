"""Find the files of a scene folder (a 3DGS output folder, optionally with LangSplat features).

Layout looked for under the scene root::

    point_cloud/iteration_<max>/point_cloud.<ext>   or a splat file at the root (below)
    cameras.json                                    or a COLMAP model (sparse/0, sparse), or a
                                                    nerfstudio transforms.json
    language_features/                              (<stem>_s.npy, <stem>_f.npy, meta.json)

The Gaussians, first found wins (so the result never depends on listing order), following the
format table (:data:`.formats.registry.FORMATS`; ``docs/formats.md`` spells out the order):

1. ``point_cloud/iteration_<N>/point_cloud.<ext>`` at the largest N that has one, ``<ext>``
   tried in the table's order of suffixes (lossless PLY first);
2. at the root: the formats' well-known names (``point_cloud.ply``, nerfstudio's
   ``splat.ply``); then per format, in table order, its files by suffix, then (for a format
   that may be a folder) its index file at the root and the sub-folders it makes one; last the
   files of a suffix that ends other formats' suffixes (``*.ply``, which says least, and is
   also the suffix of point clouds: nerfstudio's ``sparse_pc.ply`` and ``points3D.ply`` are
   passed over). Within one kind the first name in sorted order wins, with a warning that says
   how many others were passed over.

Cameras: ``cameras.json``, then ``sparse/0``, ``sparse``, then ``transforms.json``; except that
``transforms.json`` comes first when ``dataparser_transforms.json`` lies beside it (a
nerfstudio-trained splat lives in the frame only those two reproduce).

Each file may also be given explicitly and then wins over discovery.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from typing import Callable, Dict, Iterator, List, Optional, Tuple

from ..errors import PairGSError, PathLike
from .cameras.colmap import is_colmap_model
from .cameras.nerfstudio import DATAPARSER_FILE
from .cameras.reader import camera_format
from .formats import registry
from .formats.sniff import Probe

#: PLY files that are sparse point clouds, not splats (nerfstudio's, COLMAP's)
_POINT_CLOUDS = ("sparse_pc.ply", "points3D.ply")


@dataclass(frozen=True)
class SceneFiles:
    """Paths of a scene's inputs; ``None`` where a file is absent.

    ``gaussians`` is the splat file (an INRIA PLY, or another format :mod:`.gaussians` reads).
    ``gaussians_format`` and ``cameras_format`` are their formats as discovery told them
    (``None`` where it could not: reading then says why), to pass on to the readers
    (``read_gaussians(files.gaussians, files.gaussians_format)``, ``gaussian_files``,
    ``read_cameras``, ``camera_files``) so that no file is sniffed twice.
    """

    root: Optional[str]
    gaussians: Optional[str]
    cameras: Optional[str]
    features: Optional[str]
    gaussians_format: Optional[str] = None
    cameras_format: Optional[str] = None

    @property
    def paths(self) -> Dict[str, Optional[str]]:
        """The paths alone, by input."""
        return {"root": self.root, "gaussians": self.gaussians, "cameras": self.cameras, "features": self.features}


def _latest_iteration_splat(root: str) -> Optional[str]:
    base = os.path.join(root, "point_cloud")
    if not os.path.isdir(base):
        return None
    iterations = []
    for name in os.listdir(base):
        match = re.fullmatch(r"iteration_(\d+)", name)
        if match:
            iterations.append((int(match.group(1)), name))
    for _, name in sorted(iterations, reverse=True):
        for suffix in registry.splat_suffixes():
            path = os.path.join(base, name, "point_cloud" + suffix)
            if os.path.isfile(path):
                return path
    return None


def _root_kinds(root: str) -> Iterator[Tuple[List[str], Optional[str]]]:
    """The root's splat candidates, kind by kind, best kind first: (names, sorted; their format
    when sniffing found them, else None). A kind is only looked at (a folder only sniffed) when
    no earlier kind had a candidate."""
    names = sorted(name for name in os.listdir(root) if not name.startswith("."))  # listed once
    files = [name for name in names if os.path.isfile(os.path.join(root, name))]
    suffixes = registry.splat_suffixes()
    # a suffix that ends others (.ply of .compressed.ply) says least: its files are looked at last
    longer = {suffix: tuple(other for other in suffixes if other != suffix and other.endswith(suffix))
              for suffix in suffixes}
    yield [name for entry in registry.FORMATS for name in entry.names if name in files][:1], None
    for entry in registry.FORMATS:
        for suffix in entry.suffixes:
            if not longer[suffix]:
                yield [name for name in files if name.endswith(suffix)], None
        if entry.index:
            yield ([entry.index] if entry.sniff(Probe(root)) else []), entry.name
            yield [name for name in names if os.path.isdir(os.path.join(root, name))
                   and entry.sniff(Probe(os.path.join(root, name)))], entry.name
    for suffix in suffixes:
        if longer[suffix]:
            yield [name for name in files if name.endswith(suffix) and not name.endswith(longer[suffix])
                   and name not in _POINT_CLOUDS], None


def _root_splat(root: str) -> Tuple[Optional[str], Optional[str]]:
    """(path, its format when already sniffed) of the root's best splat; (None, None) for none."""
    for candidates, kind in _root_kinds(root):
        if candidates:
            if len(candidates) > 1:
                warnings.warn(f"{root}: {len(candidates)} splat files of one kind; using "
                              f"{candidates[0]}, passing over {len(candidates) - 1}", stacklevel=3)
            return os.path.join(root, candidates[0]), kind
    return None, None


def _cameras(root: str) -> Optional[str]:
    transforms = os.path.join(root, "transforms.json")
    nerfstudio = os.path.isfile(transforms)
    if nerfstudio and os.path.isfile(os.path.join(root, DATAPARSER_FILE)):
        return transforms
    for candidate in ("cameras.json", os.path.join("sparse", "0"), "sparse"):
        path = os.path.join(root, candidate)
        if candidate == "cameras.json" and os.path.isdir(path):
            raise PairGSError("is a folder where a file belongs", path)
        if (candidate == "cameras.json" and os.path.isfile(path)) or is_colmap_model(path):
            return path
    return transforms if nerfstudio else None


def discover(root: Optional[PathLike] = None, gaussians: Optional[PathLike] = None,
             cameras: Optional[PathLike] = None, features: Optional[PathLike] = None) -> SceneFiles:
    """The scene's files: explicit paths as given, the rest found under ``root``; with the
    formats of the splat and the cameras (see :class:`SceneFiles`)."""
    root = os.fspath(root) if root is not None else None
    if root is not None and os.path.isfile(root):
        raise PairGSError("is a file, not a scene folder", root)
    if root is not None and not os.path.isdir(root):
        raise PairGSError("scene folder does not exist", root)
    found_splat = found_format = found_cameras = found_features = None
    if root is not None:
        found_splat = _latest_iteration_splat(root)
        if found_splat is None:
            found_splat, found_format = _root_splat(root)
        found_cameras = _cameras(root)
        if os.path.isdir(os.path.join(root, "language_features")):
            found_features = os.path.join(root, "language_features")
    splat = os.fspath(gaussians) if gaussians is not None else found_splat
    kind = found_format if gaussians is None and found_format else _told(registry.find_format, splat)
    cameras = os.fspath(cameras) if cameras is not None else found_cameras
    return SceneFiles(root=root, gaussians=splat, cameras=cameras,
                      features=os.fspath(features) if features is not None else found_features,
                      gaussians_format=kind, cameras_format=_told(camera_format, cameras))


def _told(sniff: Callable[[str], Optional[str]], path: Optional[str]) -> Optional[str]:
    """``sniff(path)``; None for no path or one it cannot tell (reading the file says why)."""
    if path is None:
        return None
    try:
        return sniff(path)
    except PairGSError:
        return None
