"""nerfstudio cameras: ``transforms.json``, in the frame of a nerfstudio-trained splat when its
``dataparser_transforms.json`` lies beside it.

``transforms.json`` holds, per frame, ``file_path`` and ``transform_matrix`` (camera-to-world
with OpenGL camera axes: x right, y up, z back), and intrinsics ``fl_x, fl_y, cx, cy, w, h``
(per frame or shared at the top level) with optional distortion ``k1..k4, p1, p2``.

nerfstudio's data parser moves the poses before training (``auto_orient_and_center_poses``
and a scale), and the splat it exports (``ns-export gaussian-splat``) lives in that moved
frame. ``dataparser_transforms.json`` records it: ``transform`` T (3×4) and ``scale`` s, which
map the *original* data frame to the training frame, ``x_train = s · T · x_original``, where the
original frame is the one before ``applied_transform`` A (a 3×4 in ``transforms.json``; for a
dataset converted from COLMAP without one, nerfstudio assumes ``[[0,1,0],[1,0,0],[0,0,-1]]``
when ``colmap/sparse/0`` exists beside it, as here). So a pose P saved in ``transforms.json``
goes to ``T · A⁻¹ · P`` with its translation times ``s / applied_scale``, as nerfstudio's parser
does (``nerfstudio_dataparser.py``). Without ``dataparser_transforms.json`` the cameras stay in
the frame of ``transforms.json`` (that of a splat trained on it directly, e.g. by 3DGS).

The cameras are returned with OpenCV axes (x right, y down, z forward: the OpenGL y and z
columns negated), sorted by image name as nerfstudio sorts them.
"""

from __future__ import annotations

import os
import warnings
from typing import List, Tuple

import numpy as np

from ...errors import PairGSError, PathLike
from ..jsonfile import read_json
from .camera import Camera, rigid

#: camera models nerfstudio treats as pinhole (perspective) projections
_PERSPECTIVE = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"}
#: applied_transform nerfstudio assumes for a COLMAP-converted dataset saved without one
_LEGACY_COLMAP = [[0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0]]
_OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
#: the file beside transforms.json that records how nerfstudio moved the poses for training
DATAPARSER_FILE = "dataparser_transforms.json"


def is_transforms_json(path: str) -> bool:
    """Whether a ``.json`` file is a JSON object (nerfstudio) rather than a list (3DGS cameras.json)."""
    try:
        with open(path, "r", encoding="utf-8") as handle:
            head = handle.read(4096).lstrip()
    except (OSError, UnicodeDecodeError):
        return False
    return head.startswith("{")


def _load(path: str, what: str) -> dict:
    data = read_json(path)
    if not isinstance(data, dict):
        raise PairGSError(f"expected a JSON object ({what})", path)
    return data


def _matrix(value, rows: int, where: str, path: str) -> np.ndarray:
    try:
        matrix = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        matrix = np.zeros(0)
    if matrix.shape not in ((rows, 4), (4, 4)) or not np.isfinite(matrix).all():
        raise PairGSError(f"{where} must be a finite {rows}x4 (or 4x4) matrix", path)
    full = np.eye(4)
    full[:3] = matrix[:3]
    return full


def frame_transform(path: str, meta: dict) -> Tuple[np.ndarray, float]:
    """(4×4 rigid M, scale s) taking ``transforms.json`` poses to the training frame: the
    rotation of a camera-to-world goes to ``M[:3, :3] @ R``, its centre to ``s · (M @ c)``."""
    folder = os.path.dirname(path) or "."
    parser_path = os.path.join(folder, DATAPARSER_FILE)
    if not os.path.isfile(parser_path):
        return np.eye(4), 1.0
    parser = _load(parser_path, "with 'transform' and 'scale'")
    transform = _matrix(parser.get("transform"), 3, "'transform'", parser_path)
    scale = parser.get("scale")
    if not isinstance(scale, (int, float)) or isinstance(scale, bool) or not np.isfinite(scale) or scale <= 0:
        raise PairGSError("'scale' must be a positive number", parser_path)
    if "applied_transform" in meta:
        applied = _matrix(meta["applied_transform"], 3, "'applied_transform'", path)
    elif os.path.isdir(os.path.join(folder, "colmap", "sparse", "0")):
        applied = _matrix(_LEGACY_COLMAP, 3, "'applied_transform'", path)
    else:
        applied = np.eye(4)
    applied_scale = meta.get("applied_scale", 1.0)
    if not isinstance(applied_scale, (int, float)) or not np.isfinite(applied_scale) or applied_scale <= 0:
        raise PairGSError("'applied_scale' must be a positive number", path)
    return transform @ np.linalg.inv(applied), float(scale) / float(applied_scale)


def _intrinsic(frame: dict, meta: dict, key: str, where: str, path: str, default=None) -> float:
    value = frame.get(key, meta.get(key, default))
    if value is None:
        raise PairGSError(f"{where}: no '{key}' (neither in the frame nor at the top level)", path)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise PairGSError(f"{where}: '{key}' must be a number", path)
    return float(value)


def read_transforms_json(path: PathLike) -> List[Camera]:
    """Cameras of a nerfstudio ``transforms.json`` (OpenCV axes), moved into the training frame
    when ``dataparser_transforms.json`` lies beside it; sorted by image name."""
    path = os.fspath(path)
    meta = _load(path, "with 'frames'")
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise PairGSError("no 'frames' list (not a nerfstudio transforms.json?)", path)
    model = meta.get("camera_model", "OPENCV")
    if model not in _PERSPECTIVE:
        raise PairGSError(f"camera_model {model!r} is not a pinhole model ({', '.join(sorted(_PERSPECTIVE))})",
                          path)
    world, scale = frame_transform(path, meta)
    cameras, distorted = [], 0
    for index, frame in enumerate(frames):
        where = f"frame {index}"
        if not isinstance(frame, dict) or not isinstance(frame.get("file_path"), str):
            raise PairGSError(f"{where}: no 'file_path'", path)
        name = os.path.basename(frame["file_path"].rstrip("/"))
        where = f"frame {index} ({name!r})"
        if frame.get("camera_model", model) not in _PERSPECTIVE:
            raise PairGSError(f"{where}: camera_model {frame['camera_model']!r} is not a pinhole model", path)
        camera_to_world = _matrix(frame.get("transform_matrix"), 3, f"{where}: 'transform_matrix'", path)
        camera_to_world = world @ camera_to_world @ _OPENGL_TO_OPENCV
        rotation, centre = camera_to_world[:3, :3], scale * camera_to_world[:3, 3]
        if np.abs(rotation.T @ rotation - np.eye(3)).max() > 1e-4 or np.linalg.det(rotation) < 0:
            raise PairGSError(f"{where}: pose rotation is not orthonormal", path)
        world_to_camera = rigid(rotation.T, -rotation.T @ centre)
        k1, k2, p1, p2 = (_intrinsic(frame, meta, key, where, path, 0.0) for key in ("k1", "k2", "p1", "p2"))
        distortion = (k1, k2, p1, p2)
        distorted += any(abs(d) > 0 for d in distortion)
        width = _intrinsic(frame, meta, "w", where, path)
        height = _intrinsic(frame, meta, "h", where, path)
        try:
            cameras.append(Camera(world_to_camera=world_to_camera, fx=_intrinsic(frame, meta, "fl_x", where, path),
                                  fy=_intrinsic(frame, meta, "fl_y", where, path),
                                  cx=_intrinsic(frame, meta, "cx", where, path, width / 2),
                                  cy=_intrinsic(frame, meta, "cy", where, path, height / 2),
                                  width=width, height=height, name=name, distortion=distortion,
                                  model=model))
        except PairGSError as exc:
            raise exc.with_path(path) from None
    if distorted:
        warnings.warn(f"{path}: {distorted} of {len(cameras)} frames have lens distortion; 3DGS expects "
                      "undistorted images, distortion is ignored", stacklevel=2)
    return sorted(cameras, key=lambda camera: camera.name)
