"""The similarity transform from scene coordinates to the robot frame.

3DGS scenes from COLMAP have an arbitrary scale and frame; grippers and planners are metric.
``Sim3`` maps scene points p to s·R·p + t in the node's ``frame_id``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import PairGSError


@dataclass(frozen=True)
class Sim3:
    """scale s > 0, rotation as a quaternion (x, y, z, w) (normalised here), translation (3,)."""

    scale: float = 1.0
    rotation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
    translation: Sequence[float] = (0.0, 0.0, 0.0)
    _matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        try:
            scale = float(self.scale)
        except (TypeError, ValueError):
            scale = float("nan")
        if not (np.isfinite(scale) and scale > 0):
            raise PairGSError(f"scene_scale must be a positive number, got {self.scale}")
        try:
            quat = np.asarray(self.rotation, np.float64)
            translation = np.asarray(self.translation, np.float64)
        except (TypeError, ValueError):
            raise PairGSError("scene_rotation and scene_translation must be lists of numbers") from None
        if quat.shape != (4,) or not np.isfinite(quat).all() or np.linalg.norm(quat) < 1e-12:
            raise PairGSError(f"scene_rotation must be a non-zero quaternion [x, y, z, w], got {list(self.rotation)}")
        if translation.shape != (3,) or not np.isfinite(translation).all():
            raise PairGSError(f"scene_translation must be 3 finite numbers, got {list(self.translation)}")
        quat = quat / np.linalg.norm(quat)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "rotation", tuple(quat.tolist()))
        object.__setattr__(self, "translation", tuple(translation.tolist()))
        object.__setattr__(self, "_matrix", scale * Rotation.from_quat(quat).as_matrix())

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) s·R."""
        return self._matrix

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) scene points -> (N, 3) float32 points in the target frame."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        return (points @ self._matrix.T + np.asarray(self.translation)).astype(np.float32)
