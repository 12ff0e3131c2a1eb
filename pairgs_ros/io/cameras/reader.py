"""Cameras from whichever file holds them: a 3DGS ``cameras.json``, a COLMAP model folder or a
nerfstudio ``transforms.json``; and the files they are read from (for hashing a scene's inputs).

:func:`camera_format` tells the three apart once; :func:`read_cameras` and :func:`camera_files`
take its answer so that a caller that has it does not look at the file again.
"""

from __future__ import annotations

import os
import warnings
from typing import List, Optional

from ...errors import PairGSError, PathLike
from ..features import image_stem
from .camera import Camera
from .cameras_json import read_cameras_json
from .colmap import read_colmap
from .nerfstudio import DATAPARSER_FILE, is_transforms_json, read_transforms_json

#: camera format name -> its reader
CAMERA_READERS = {"colmap": read_colmap, "cameras.json": read_cameras_json, "transforms.json": read_transforms_json}


def camera_format(path: PathLike) -> str:
    """The camera format of ``path``, a key of :data:`CAMERA_READERS`: a folder is a COLMAP model,
    a ``.json`` holding an object is nerfstudio's ``transforms.json``, one holding a list 3DGS's
    ``cameras.json``; PairGSError for anything else."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return "colmap"
    if path.endswith(".json"):
        return "transforms.json" if is_transforms_json(path) else "cameras.json"
    raise PairGSError("not a cameras.json, transforms.json or COLMAP model folder", path)


def read_cameras(path: PathLike, format: Optional[str] = None) -> List[Camera]:
    """Cameras from a 3DGS ``cameras.json``, a COLMAP model folder or a nerfstudio ``transforms.json``.

    ``format`` is :func:`camera_format`'s answer when the caller has it (the file is then not
    looked at twice).
    """
    path = os.fspath(path)
    cameras = CAMERA_READERS[format or camera_format(path)](path)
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


def camera_files(path: PathLike, format: Optional[str] = None) -> List[str]:
    """The files cameras are read from: a COLMAP model's, a ``cameras.json``, or a
    ``transforms.json`` with the ``dataparser_transforms.json`` beside it."""
    path = os.fspath(path)
    kind = format or camera_format(path)
    if kind == "colmap":
        return sorted(os.path.join(path, f) for f in os.listdir(path) if f.startswith(("cameras.", "images.")))
    parser = os.path.join(os.path.dirname(path), DATAPARSER_FILE)
    return [path, parser] if kind == "transforms.json" and os.path.isfile(parser) else [path]
