"""Find the files of a scene folder (a 3DGS output folder, optionally with LangSplat features).

Layout looked for under the scene root::

    point_cloud/iteration_<max>/point_cloud.<ext>   or a splat file at the root (below)
    cameras.json                                    or a COLMAP model (sparse/0, sparse), or a
                                                    nerfstudio transforms.json
    language_features/                              (<stem>_s.npy, <stem>_f.npy, meta.json)

The Gaussians, first found wins (so the result never depends on listing order):

1. ``point_cloud/iteration_<N>/point_cloud.<ext>`` at the largest N that has one, ``<ext>``
   tried in the order of :data:`SPLAT_SUFFIXES` (lossless PLY first, then the quantised
   formats: ``.compressed.ply``, ``.sog``, ``.spz``, ``.splat``);
2. at the root: ``point_cloud.ply``, then nerfstudio's ``splat.ply``, then ``*.compressed.ply``,
   ``*.sog``, a SOG ``meta.json`` at the root, a sub-folder holding a SOG ``meta.json``,
   ``*.spz``, ``*.splat``, and last any other ``*.ply`` (not nerfstudio's ``sparse_pc.ply``
   nor ``points3D.ply``); within one kind the first name in sorted order, with a warning that
   says how many others were passed over.

Cameras: ``cameras.json``, then ``sparse/0``, ``sparse``, then ``transforms.json``; except that
``transforms.json`` comes first when ``dataparser_transforms.json`` lies beside it (a
nerfstudio-trained splat lives in the frame only those two reproduce).

Each file may also be given explicitly and then wins over discovery.
"""

from __future__ import annotations

import glob
import os
import re
import warnings
from dataclasses import dataclass
from typing import List, Optional

from ..errors import PairGSError, PathLike
from .cameras import Camera, read_cameras_json, read_colmap
from .features import image_stem
from .formats.detect import is_sog_meta
from .formats.nerfstudio import is_transforms_json, read_transforms_json

#: splat file endings a ``point_cloud/iteration_<N>/point_cloud.<ext>`` may have, best first
SPLAT_SUFFIXES = (".ply", ".compressed.ply", ".sog", ".spz", ".splat")
#: PLY files that are sparse point clouds, not splats (nerfstudio's, COLMAP's)
_POINT_CLOUDS = ("sparse_pc.ply", "points3D.ply")


@dataclass(frozen=True)
class SceneFiles:
    """Paths of a scene's inputs; ``None`` where a file is absent.

    ``gaussians`` is the splat file (an INRIA PLY, or another format :mod:`.gaussians` reads).
    """

    root: Optional[str]
    gaussians: Optional[str]
    cameras: Optional[str]
    features: Optional[str]


def is_colmap_model(path: str) -> bool:
    return os.path.isdir(path) and any(
        os.path.isfile(os.path.join(path, f"cameras{ext}")) for ext in (".bin", ".txt"))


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
        for suffix in SPLAT_SUFFIXES:
            path = os.path.join(base, name, "point_cloud" + suffix)
            if os.path.isfile(path):
                return path
    return None


def _root_splat(root: str) -> Optional[str]:
    def files(pattern: str) -> List[str]:
        return sorted(path for path in glob.glob(os.path.join(glob.escape(root), pattern)) if os.path.isfile(path))

    sog_folders = sorted(os.path.join(root, name) for name in os.listdir(root)
                         if not name.startswith(".") and is_sog_meta(os.path.join(root, name, "meta.json")))
    kinds = [
        [os.path.join(root, name) for name in ("point_cloud.ply", "splat.ply")
         if os.path.isfile(os.path.join(root, name))][:1],
        files("*.compressed.ply"), files("*.sog"),
        [os.path.join(root, "meta.json")] if is_sog_meta(os.path.join(root, "meta.json")) else [],
        sog_folders, files("*.spz"), files("*.splat"),
        [path for path in files("*.ply") if not path.endswith(".compressed.ply")
         and os.path.basename(path) not in _POINT_CLOUDS],
    ]
    for candidates in kinds:
        if candidates:
            if len(candidates) > 1:
                warnings.warn(f"{root}: {len(candidates)} splat files of one kind; using "
                              f"{os.path.basename(candidates[0])}, passing over {len(candidates) - 1}",
                              stacklevel=3)
            return candidates[0]
    return None


def _cameras(root: str) -> Optional[str]:
    transforms = os.path.join(root, "transforms.json")
    nerfstudio = os.path.isfile(transforms)
    if nerfstudio and os.path.isfile(os.path.join(root, "dataparser_transforms.json")):
        return transforms
    for candidate in ("cameras.json", os.path.join("sparse", "0"), "sparse"):
        path = os.path.join(root, candidate)
        if (candidate == "cameras.json" and os.path.isfile(path)) or is_colmap_model(path):
            return path
    return transforms if nerfstudio else None


def discover(root: Optional[PathLike] = None, gaussians: Optional[PathLike] = None,
             cameras: Optional[PathLike] = None, features: Optional[PathLike] = None) -> SceneFiles:
    """The scene's files: explicit paths as given, the rest found under ``root``."""
    root = os.fspath(root) if root is not None else None
    if root is not None and os.path.isfile(root):
        raise PairGSError("is a file, not a scene folder", root)
    if root is not None and not os.path.isdir(root):
        raise PairGSError("scene folder does not exist", root)
    found_splat = found_cameras = found_features = None
    if root is not None:
        found_splat = _latest_iteration_splat(root) or _root_splat(root)
        found_cameras = _cameras(root)
        if os.path.isdir(os.path.join(root, "language_features")):
            found_features = os.path.join(root, "language_features")
    return SceneFiles(root=root,
                      gaussians=os.fspath(gaussians) if gaussians is not None else found_splat,
                      cameras=os.fspath(cameras) if cameras is not None else found_cameras,
                      features=os.fspath(features) if features is not None else found_features)


def read_cameras(path: PathLike) -> List[Camera]:
    """Cameras from a 3DGS ``cameras.json``, a COLMAP model folder or a nerfstudio ``transforms.json``."""
    path = os.fspath(path)
    if os.path.isdir(path):
        cameras = read_colmap(path)
    elif path.endswith(".json"):
        cameras = read_transforms_json(path) if is_transforms_json(path) else read_cameras_json(path)
    else:
        raise PairGSError("not a cameras.json, transforms.json or COLMAP model folder", path)
    _warn_repeated_names(cameras, path)
    return cameras


def _warn_repeated_names(cameras: List[Camera], path: str) -> None:
    """Cameras are matched to images by name stem: a repeated stem would hide all but one."""
    seen, repeated = set(), []
    for camera in cameras:
        stem = image_stem(camera.name)
        if stem in seen:
            repeated.append(camera.name)
        seen.add(stem)
    if repeated:
        warnings.warn(f"{path}: {len(repeated)} of {len(cameras)} cameras repeat the image name of an earlier "
                      f"one (e.g. {repeated[0]!r}); the first camera of each name is used", stacklevel=3)


def camera_files(path: PathLike) -> List[str]:
    """The files cameras are read from: a COLMAP model's, a ``cameras.json``, or a
    ``transforms.json`` with the ``dataparser_transforms.json`` beside it."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return sorted(os.path.join(path, f) for f in os.listdir(path) if f.startswith(("cameras.", "images.")))
    parser = os.path.join(os.path.dirname(path), "dataparser_transforms.json")
    return [path, parser] if path.endswith(".json") and os.path.isfile(parser) and is_transforms_json(path) else [path]
