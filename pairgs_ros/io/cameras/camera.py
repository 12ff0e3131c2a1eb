"""The pinhole camera every reader returns and every stage uses.

``Camera`` has OpenCV axes (x right, y down, z forward); pixel (x, y) covers [x, x+1) × [y, y+1)
and is sampled at its centre (x+0.5, y+0.5).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from ...errors import PairGSError


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a (3, 3) rotation and a (3,) translation."""
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, translation
    return matrix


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
