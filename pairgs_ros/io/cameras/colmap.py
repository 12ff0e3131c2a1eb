"""COLMAP models (``cameras`` / ``images``, .bin or .txt): the poses and intrinsics of a sparse
reconstruction.

COLMAP is read by a small reader here rather than pycolmap: pycolmap needs a complete model
(cameras, images and points3D) where PairGS needs only the poses, and ``pairgs inspect`` must
read a lone ``cameras.bin``. The formats are COLMAP's documented ones
(https://colmap.github.io/format.html); only the fields used here are parsed.
"""

from __future__ import annotations

import os
import struct
import warnings
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from ...errors import PairGSError, PathLike
from .camera import Camera, rigid

#: COLMAP camera model id -> (name, number of parameters)
COLMAP_MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4),
                 3: ("RADIAL", 5), 4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12),
                 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5),
                 10: ("THIN_PRISM_FISHEYE", 12)}
_SUPPORTED = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"}


def is_colmap_model(path: str) -> bool:
    """Whether ``path`` is a folder holding a COLMAP ``cameras.bin`` or ``cameras.txt``."""
    return os.path.isdir(path) and any(
        os.path.isfile(os.path.join(path, f"cameras{ext}")) for ext in (".bin", ".txt"))


def _rotation_from_quat(qvec) -> np.ndarray:
    """(3, 3) rotation of a COLMAP quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(qvec, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


@dataclass(frozen=True)
class ColmapIntrinsics:
    """One entry of COLMAP's cameras file."""

    camera_id: int
    model: str
    width: int
    height: int
    params: Tuple[float, ...]

    def camera(self, world_to_camera: np.ndarray, name: str) -> Camera:
        p = self.params
        if self.model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
            fx = fy = p[0]
            cx, cy, distortion = p[1], p[2], p[3:]
        else:  # PINHOLE, OPENCV
            fx, fy, cx, cy, distortion = p[0], p[1], p[2], p[3], p[4:]
        return Camera(world_to_camera=world_to_camera, fx=fx, fy=fy, cx=cx, cy=cy, width=self.width,
                      height=self.height, name=name, distortion=distortion, model=self.model)


def _check_model(model_id, path) -> Tuple[str, int]:
    if model_id not in COLMAP_MODELS:
        raise PairGSError(f"unknown COLMAP camera model id {model_id}", path)
    return COLMAP_MODELS[model_id]


def _read_cameras_bin(path: str) -> Dict[int, ColmapIntrinsics]:
    with open(path, "rb") as handle:
        data = handle.read()
    try:
        (count,) = struct.unpack_from("<Q", data, 0)
        offset, cameras = 8, {}
        for _ in range(count):
            camera_id, model_id, width, height = struct.unpack_from("<iiQQ", data, offset)
            name, n_params = _check_model(model_id, path)
            params = struct.unpack_from(f"<{n_params}d", data, offset + 24)
            offset += 24 + 8 * n_params
            cameras[camera_id] = ColmapIntrinsics(camera_id, name, width, height, params)
    except struct.error:
        raise PairGSError("truncated COLMAP cameras file", path) from None
    if offset != len(data):
        raise PairGSError(f"{len(data) - offset} trailing bytes after {count} cameras", path)
    return cameras


def _read_cameras_txt(path: str) -> Dict[int, ColmapIntrinsics]:
    names = {name: (model_id, n) for model_id, (name, n) in COLMAP_MODELS.items()}
    cameras = {}
    with open(path, "r", encoding="utf-8") as handle:
        for line_no, line in enumerate(handle, 1):
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            try:
                model = fields[1]
                if model not in names:
                    raise PairGSError(f"line {line_no}: unknown camera model {model!r}", path)
                params = tuple(float(v) for v in fields[4:])
                if len(params) != names[model][1]:
                    raise PairGSError(f"line {line_no}: {model} takes {names[model][1]} parameters, "
                                      f"got {len(params)}", path)
                cameras[int(fields[0])] = ColmapIntrinsics(int(fields[0]), model, int(fields[2]),
                                                           int(fields[3]), params)
            except (IndexError, ValueError):
                raise PairGSError(f"line {line_no}: malformed camera line", path) from None
    return cameras


def _read_images_bin(path: str) -> List[Tuple[str, int, np.ndarray]]:
    with open(path, "rb") as handle:
        data = handle.read()
    images = []
    try:
        (count,) = struct.unpack_from("<Q", data, 0)
        offset = 8
        for _ in range(count):
            values = struct.unpack_from("<i7di", data, offset)
            offset += 64
            end = data.index(b"\x00", offset)
            name = data[offset:end].decode("utf-8")
            (n_points,) = struct.unpack_from("<Q", data, end + 1)
            offset = end + 9 + 24 * n_points  # skip the 2D points: (x, y, point3D_id) each
            if offset > len(data):
                raise struct.error("points beyond the end")
            qvec, tvec, camera_id = values[1:5], values[5:8], values[8]
            images.append((name, camera_id, rigid(_rotation_from_quat(qvec), tvec)))
    except (struct.error, ValueError, UnicodeDecodeError):
        raise PairGSError("truncated or malformed COLMAP images file", path) from None
    return images


def _read_images_txt(path: str) -> List[Tuple[str, int, np.ndarray]]:
    images = []
    with open(path, "r", encoding="utf-8") as handle:
        lines = [line for line in handle if not line.startswith("#")]
    # Each image takes two lines: the pose, then its 2D points (possibly empty).
    for index in range(0, len(lines), 2):
        fields = lines[index].split()
        if not fields:
            continue
        try:
            qvec = [float(v) for v in fields[1:5]]
            tvec = [float(v) for v in fields[5:8]]
            camera_id, name = int(fields[8]), " ".join(fields[9:])
        except (IndexError, ValueError):
            raise PairGSError(f"malformed image line: {lines[index].strip()[:80]!r}", path) from None
        if not name:
            raise PairGSError(f"image line without a name: {lines[index].strip()[:80]!r}", path)
        images.append((name, camera_id, rigid(_rotation_from_quat(qvec), tvec)))
    return images


def _model_file(folder: str, stem: str) -> str:
    for ext in (".bin", ".txt"):
        candidate = os.path.join(folder, stem + ext)
        if os.path.isfile(candidate):
            return candidate
    raise PairGSError(f"COLMAP model is missing {stem}.bin / {stem}.txt", folder)


def read_colmap_intrinsics(path: PathLike) -> Dict[int, ColmapIntrinsics]:
    """COLMAP ``cameras.bin`` or ``cameras.txt`` (a file, or a model folder holding one)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        path = _model_file(path, "cameras")
    if not os.path.isfile(path):
        raise PairGSError("no such file", path)
    cameras = _read_cameras_bin(path) if path.endswith(".bin") else _read_cameras_txt(path)
    if not cameras:
        raise PairGSError("no cameras", path)
    return cameras


def read_colmap(folder: PathLike) -> List[Camera]:
    """Cameras of a COLMAP model folder (``sparse/0``), one per registered image, sorted by name.

    Distortion parameters are kept on each camera, with one warning: 3DGS expects undistorted
    images, so a distorted model usually means the images were not undistorted first.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise PairGSError("not a COLMAP model folder", folder)
    intrinsics = read_colmap_intrinsics(folder)
    images_path = _model_file(folder, "images")
    images = _read_images_bin(images_path) if images_path.endswith(".bin") else _read_images_txt(images_path)
    if not images:
        raise PairGSError("no registered images", images_path)
    unsupported = {c.model for c in intrinsics.values()} - _SUPPORTED
    if unsupported:
        raise PairGSError(f"unsupported camera model(s) {', '.join(sorted(unsupported))}; "
                          f"supported: {', '.join(sorted(_SUPPORTED))}", folder)
    distorted = [c for c in intrinsics.values() if any(abs(d) > 0 for d in c.camera(np.eye(4), "").distortion)]
    if distorted:
        warnings.warn(f"{folder}: {len(distorted)} camera(s) have lens distortion "
                      f"({distorted[0].model}); 3DGS expects undistorted images, distortion is ignored",
                      stacklevel=2)
    cameras = []
    for name, camera_id, w2c in sorted(images, key=lambda item: item[0]):
        if camera_id not in intrinsics:
            raise PairGSError(f"image {name!r} refers to unknown camera id {camera_id}", images_path)
        try:
            cameras.append(intrinsics[camera_id].camera(w2c, name))
        except PairGSError as exc:
            raise exc.with_path(images_path) from None
    return cameras
