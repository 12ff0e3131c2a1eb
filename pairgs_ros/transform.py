"""The similarity transform from scene coordinates to the robot frame.

3DGS scenes from COLMAP have an arbitrary scale and frame; grippers and planners are metric.
``Sim3`` maps scene points p to s·R·p + t in the node's ``frame_id``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import PairGSError


def rigid_motion(rotation: Sequence[float], translation: Sequence[float], rotation_name: str = "a motion's rotation",
                 translation_name: str = "a motion's translation") -> Tuple[tuple, tuple]:
    """(unit quaternion x, y, z, w, translation) of a rigid motion; PairGSError, naming the
    fields, when either is not finite numbers of the right count or the quaternion is zero."""
    try:
        quat, shift = np.asarray(rotation, np.float64), np.asarray(translation, np.float64)
    except (TypeError, ValueError):
        raise PairGSError(f"{rotation_name} and {translation_name} must be lists of numbers") from None
    if quat.shape != (4,) or not np.isfinite(quat).all() or np.linalg.norm(quat) < 1e-12:
        raise PairGSError(f"{rotation_name} must be a non-zero quaternion [x, y, z, w], got {quat.tolist()}")
    if shift.shape != (3,) or not np.isfinite(shift).all():
        raise PairGSError(f"{translation_name} must be 3 finite numbers, got {shift.tolist()}")
    return tuple((quat / np.linalg.norm(quat)).tolist()), tuple(shift.tolist())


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
        rotation, translation = rigid_motion(self.rotation, self.translation, "scene_rotation", "scene_translation")
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)
        object.__setattr__(self, "_matrix", scale * Rotation.from_quat(rotation).as_matrix())

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) s·R."""
        return self._matrix

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) scene points -> (N, 3) float32 points in the target frame."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        return (points @ self._matrix.T + np.asarray(self.translation)).astype(np.float32)
