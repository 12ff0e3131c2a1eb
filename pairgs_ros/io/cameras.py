"""Pinhole cameras, and their readers: 3DGS ``cameras.json`` and COLMAP models (``cameras`` /
``images``, .bin or .txt).

``Camera`` has OpenCV axes (x right, y down, z forward); pixel (x, y) covers [x, x+1) × [y, y+1)
and is sampled at its centre (x+0.5, y+0.5).

COLMAP is read by a small reader here rather than pycolmap: pycolmap needs a complete model
(cameras, images and points3D) where PairGS needs only the poses, and ``pairgs inspect`` must
read a lone ``cameras.bin``. The formats are COLMAP's documented ones
(https://colmap.github.io/format.html); only the fields used here are parsed.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import struct
import warnings
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import PairGSError, PathLike
from .atomic import atomic_write_text
from .jsonfile import read_json

#: COLMAP camera model id -> (name, number of parameters)
COLMAP_MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4),
                 3: ("RADIAL", 5), 4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12),
                 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5),
                 10: ("THIN_PRISM_FISHEYE", 12)}
_SUPPORTED = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"}


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera with OpenCV axes (x right, y down, z forward).

    Attributes
    ----------
    world_to_camera : (4, 4) float64
        Rigid transform from scene to camera coordinates (rotation must be orthonormal).
    fx, fy, cx, cy : float
        Intrinsics in pixels; pixel (x, y) is sampled at (x+0.5, y+0.5).
    width, height : int
    name : str
        The image's name (its stem matches language-feature files).
    distortion : tuple of float
        Lens distortion of the source model (COLMAP order), kept for reference; rendering and
        lifting ignore it because 3DGS trains on undistorted images.
    model : str
        Source camera model name (e.g. ``PINHOLE``, ``SIMPLE_RADIAL``).
    """

    world_to_camera: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    name: str = ""
    distortion: Tuple[float, ...] = ()
    model: str = "PINHOLE"

    def __post_init__(self):
        label = f"camera {self.name!r}" if self.name else "camera"
        w2c = np.asarray(self.world_to_camera, dtype=np.float64)
        if w2c.shape != (4, 4):
            raise PairGSError(f"{label}: world_to_camera has shape {w2c.shape}, expected (4, 4)")
        if not np.isfinite(w2c).all():
            raise PairGSError(f"{label}: pose contains NaN or inf")
        rotation = w2c[:3, :3]
        if np.abs(rotation @ rotation.T - np.eye(3)).max() > 1e-4 or np.linalg.det(rotation) < 0:
            raise PairGSError(f"{label}: rotation is not orthonormal (a proper rotation)")
        for key in ("width", "height"):
            value = getattr(self, key)
            whole = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) \
                and int(value) == value
            if not whole or int(value) < 1:
                raise PairGSError(f"{label}: {key} must be a positive integer, got {value}")
            object.__setattr__(self, key, int(value))
        for key in ("fx", "fy"):
            value = float(getattr(self, key))
            if not math.isfinite(value):
                raise PairGSError(f"{label}: focal length {key} is not finite ({value:g})")
            if not value > 0:
                raise PairGSError(f"{label}: focal length {key} must be > 0, got {value:g}")
            object.__setattr__(self, key, value)
        for key in ("cx", "cy"):
            value = float(getattr(self, key))
            if not math.isfinite(value):
                raise PairGSError(f"{label}: principal point {key} is not finite")
            object.__setattr__(self, key, value)
        object.__setattr__(self, "world_to_camera", w2c)
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) world-to-camera rotation."""
        return self.world_to_camera[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        """(3,) world-to-camera translation."""
        return self.world_to_camera[:3, 3]

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in scene coordinates."""
        return -self.rotation.T @ self.translation

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera at another resolution (intrinsics scaled per axis)."""
        sx, sy = width / self.width, height / self.height
        return Camera(world_to_camera=self.world_to_camera, fx=self.fx * sx, fy=self.fy * sy,
                      cx=self.cx * sx, cy=self.cy * sy, width=width, height=height, name=self.name,
                      distortion=self.distortion, model=self.model)


def _rotation_from_quat(qvec) -> np.ndarray:
    """(3, 3) rotation of a COLMAP quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(qvec, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def _rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, translation
    return matrix


# --------------------------------------------------------------------------- 3DGS cameras.json


def read_cameras_json(path: PathLike) -> List[Camera]:
    """Cameras of a 3DGS ``cameras.json``: entries with ``img_name``, ``width``, ``height``,
    ``position`` (camera centre), ``rotation`` (3×3 camera-to-world), ``fx``, ``fy``; the
    principal point is the image centre."""
    path = os.fspath(path)
    entries = read_json(path)
    if not isinstance(entries, list) or not entries:
        raise PairGSError("expected a non-empty JSON list of cameras", path)
    cameras = []
    for index, entry in enumerate(entries):
        where = f"camera {index}"
        try:
            name = str(entry.get("img_name", entry.get("id", index)))
            where = f"camera {index} ({name!r})"
            rotation = np.asarray(entry["rotation"], dtype=np.float64)
            position = np.asarray(entry["position"], dtype=np.float64)
            width, height = entry["width"], entry["height"]
            fx, fy = float(entry["fx"]), float(entry["fy"])
        except KeyError as exc:
            raise PairGSError(f"{where}: missing field {exc.args[0]!r}", path) from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise PairGSError(f"{where}: malformed entry ({exc})", path) from None
        if rotation.shape != (3, 3) or position.shape != (3,):
            raise PairGSError(f"{where}: rotation must be 3x3 and position 3 numbers", path)
        if not (np.isfinite(rotation).all() and np.isfinite(position).all()):
            raise PairGSError(f"{where}: pose contains NaN or inf", path)
        if np.abs(rotation.T @ rotation - np.eye(3)).max() > 1e-4 or np.linalg.det(rotation) < 0:
            raise PairGSError(f"{where}: rotation is not orthonormal", path)
        try:
            cameras.append(Camera(world_to_camera=_rigid(rotation.T, -rotation.T @ position),
                                  fx=fx, fy=fy, cx=width / 2.0, cy=height / 2.0, width=width,
                                  height=height, name=name))
        except PairGSError as exc:
            raise exc.with_path(path) from None
        except TypeError as exc:
            raise PairGSError(f"{where}: malformed entry ({exc})", path) from None
    return cameras


def write_cameras_json(cameras: Sequence[Camera], path: PathLike) -> None:
    """Write cameras in the 3DGS ``cameras.json`` layout (atomic). The layout has no principal
    point: readers put it at the image centre, so cameras with another one are refused."""
    entries = []
    for index, camera in enumerate(cameras):
        if abs(camera.cx - camera.width / 2) > 1e-6 or abs(camera.cy - camera.height / 2) > 1e-6:
            raise PairGSError(f"camera {camera.name!r}: cameras.json cannot store an off-centre "
                              "principal point", path)
        entries.append({"id": index, "img_name": camera.name, "width": camera.width,
                        "height": camera.height, "position": camera.center.tolist(),
                        "rotation": camera.rotation.T.tolist(), "fx": camera.fx, "fy": camera.fy})
    atomic_write_text(path, json.dumps(entries, indent=1) + "\n")


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) world-to-camera of an OpenCV camera at ``eye`` looking at ``target``, image up ≈ ``up``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:  # looking straight along ``up``: any right vector will do
        right = np.cross(forward, [1.0, 0.0, 0.0] if abs(forward[0]) < 0.9 else [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    camera_to_world = np.stack([right, down, forward], axis=1)
    return _rigid(camera_to_world.T, -camera_to_world.T @ eye)


def orbit_cameras(target, radius: float, elevations_deg: Sequence[float], count: int, width: int,
                  height: int, fov_x_deg: float = 60.0, prefix: str = "view", phase_deg: float = 0.0
                  ) -> List[Camera]:
    """``count`` cameras spread over rings of a hemisphere (z up) around ``target``, all looking at it.

    Ring ``r`` sits at ``elevations_deg[r]`` and holds a share of the cameras proportional to its
    circumference; azimuths are offset between rings so that views do not line up.
    """
    if count < 1 or not elevations_deg:
        raise PairGSError("orbit_cameras needs count >= 1 and at least one elevation")
    weights = np.cos(np.radians(elevations_deg))
    per_ring = np.floor(count * weights / weights.sum()).astype(int)
    per_ring[np.argsort(-weights)[: count - per_ring.sum()]] += 1
    focal = 0.5 * width / np.tan(np.radians(fov_x_deg) / 2)
    cameras, target = [], np.asarray(target, dtype=np.float64)
    for ring, (elevation, n) in enumerate(zip(np.radians(elevations_deg), per_ring)):
        for k in range(n):
            azimuth = 2 * np.pi * k / n + np.radians(phase_deg) + ring * 0.7
            eye = target + radius * np.array([np.cos(elevation) * np.cos(azimuth),
                                              np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
            cameras.append(Camera(world_to_camera=look_at(eye, target), fx=focal, fy=focal, cx=width / 2,
                                  cy=height / 2, width=width, height=height,
                                  name=f"{prefix}_{len(cameras):04d}"))
    return cameras


# --------------------------------------------------------------------------- COLMAP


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
            images.append((name, camera_id, _rigid(_rotation_from_quat(qvec), tvec)))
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
        images.append((name, camera_id, _rigid(_rotation_from_quat(qvec), tvec)))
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
