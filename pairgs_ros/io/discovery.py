"""Find the files of a scene folder (a 3DGS output folder, optionally with LangSplat features).

Layout looked for under the scene root::

    point_cloud/iteration_<max>/point_cloud.ply   (or point_cloud.ply at the root)
    cameras.json                                  (or a COLMAP model: sparse/0, or sparse)
    language_features/                            (<stem>_s.npy, <stem>_f.npy, meta.json)

Each file may also be given explicitly and then wins over discovery.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import List, Optional

from ..errors import PairGSError, PathLike
from .cameras import Camera, read_cameras_json, read_colmap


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


def _latest_iteration_ply(root: str) -> Optional[str]:
    base = os.path.join(root, "point_cloud")
    if not os.path.isdir(base):
        return None
    iterations = []
    for name in os.listdir(base):
        match = re.fullmatch(r"iteration_(\d+)", name)
        if match and os.path.isfile(os.path.join(base, name, "point_cloud.ply")):
            iterations.append((int(match.group(1)), name))
    if not iterations:
        return None
    return os.path.join(base, max(iterations)[1], "point_cloud.ply")


def discover(root: Optional[PathLike] = None, gaussians: Optional[PathLike] = None,
             cameras: Optional[PathLike] = None, features: Optional[PathLike] = None) -> SceneFiles:
    """The scene's files: explicit paths as given, the rest found under ``root``."""
    root = os.fspath(root) if root is not None else None
    if root is not None and not os.path.isdir(root):
        raise PairGSError("scene folder does not exist", root)
    found_ply = found_cameras = found_features = None
    if root is not None:
        found_ply = _latest_iteration_ply(root)
        if found_ply is None and os.path.isfile(os.path.join(root, "point_cloud.ply")):
            found_ply = os.path.join(root, "point_cloud.ply")
        for candidate in ("cameras.json", os.path.join("sparse", "0"), "sparse"):
            path = os.path.join(root, candidate)
            if (candidate == "cameras.json" and os.path.isfile(path)) or is_colmap_model(path):
                found_cameras = path
                break
        if os.path.isdir(os.path.join(root, "language_features")):
            found_features = os.path.join(root, "language_features")
    return SceneFiles(root=root,
                      gaussians=os.fspath(gaussians) if gaussians is not None else found_ply,
                      cameras=os.fspath(cameras) if cameras is not None else found_cameras,
                      features=os.fspath(features) if features is not None else found_features)


def read_cameras(path: PathLike) -> List[Camera]:
    """Cameras from a 3DGS ``cameras.json`` or a COLMAP model folder."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return read_colmap(path)
    if path.endswith(".json"):
        return read_cameras_json(path)
    raise PairGSError("not a cameras.json file or a COLMAP model folder", path)
