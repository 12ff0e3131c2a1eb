"""Where the scene sits on the robot: a similarity transform from point pairs (``pairgs register``).

A reconstructed scene has its own scale and frame. Pick three or more points in the scene (in
RViz, on the published clouds, with the node's ``scene_scale`` 1) and measure the same points
on the robot (touch them with the gripper, read them in the robot's frame): the least-squares
similarity q ≈ s·R·p + t over the pairs (Umeyama 1991; the rotation by scipy's
``Rotation.align_vectors``, the Kabsch solution, the scale and translation in closed form) splits
into what the node keeps, the scale (``scene_scale``: the clouds come in metres, in frame
``pairgs_scene``), and what tf2 keeps, the rigid transform ``pairgs_scene`` → robot frame,
published by ``static_transform_publisher``.

Pairs file: one pair per line, ``px py pz qx qy qz`` (scene point, robot point), separated by
spaces or commas; ``#`` starts a comment. No ROS here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import List

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import PairGSError, PathLike

#: The scene points must span a plane: the second-largest spread at least this fraction of the largest.
MIN_SPREAD_RATIO = 1e-3
SCENE_FRAME = "pairgs_scene"


@dataclass(frozen=True)
class Registration:
    """scale s, the rigid transform pairgs_scene -> robot (``rotation`` x, y, z, w and
    ``translation``), and ``residuals`` (n,): |s·R·p + t − q| of each pair, in robot units."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    residuals: np.ndarray

    def static_transform_command(self, frame_id: str, child_frame_id: str = SCENE_FRAME) -> str:
        """The ``ros2 run tf2_ros static_transform_publisher`` line that publishes the transform."""
        (x, y, z), (qx, qy, qz, qw) = self.translation, self.rotation
        return (f"ros2 run tf2_ros static_transform_publisher --x {x:.6g} --y {y:.6g} --z {z:.6g} "
                f"--qx {qx:.6g} --qy {qy:.6g} --qz {qz:.6g} --qw {qw:.6g} "
                f"--frame-id {frame_id} --child-frame-id {child_frame_id}")

    def node_parameters(self, child_frame_id: str = SCENE_FRAME) -> str:
        """The node's ``--ros-args`` for this registration."""
        return f"-p scene_scale:={self.scale:.6g} -p frame_id:={child_frame_id}"

    def to_dict(self) -> dict:
        return {"scale": self.scale, "rotation": self.rotation.tolist(), "translation": self.translation.tolist(),
                "residuals": self.residuals.tolist(), "rms": float(np.sqrt(np.mean(self.residuals ** 2))),
                "max": float(self.residuals.max())}


def register(scene_points: np.ndarray, robot_points: np.ndarray) -> Registration:
    """The similarity that maps ``scene_points`` (n, 3) onto ``robot_points`` (n, 3), n ≥ 3
    (see the module docstring); PairGSError when fewer than three pairs are given or the
    scene points do not span a plane (a rotation about their line would be a guess)."""
    scene = np.asarray(scene_points, np.float64).reshape(-1, 3)
    robot = np.asarray(robot_points, np.float64).reshape(-1, 3)
    if len(scene) != len(robot):
        raise PairGSError(f"{len(scene)} scene points but {len(robot)} robot points")
    if len(scene) < 3:
        raise PairGSError(f"need at least 3 point pairs, got {len(scene)}")
    scene_centred, robot_centred = scene - scene.mean(axis=0), robot - robot.mean(axis=0)
    for name, centred in (("scene", scene_centred), ("robot", robot_centred)):
        spread = np.linalg.svd(centred, compute_uv=False)
        if spread[0] == 0 or spread[1] < MIN_SPREAD_RATIO * spread[0]:
            raise PairGSError(f"the {name} points lie on a line (or coincide): pick three or more that span a plane")
    rotation, _ = Rotation.align_vectors(robot_centred, scene_centred)
    rotated = rotation.apply(scene_centred)
    scale = float(np.sum(robot_centred * rotated) / np.sum(scene_centred ** 2))  # > 0 for the best rotation
    translation = robot.mean(axis=0) - scale * rotation.apply(scene.mean(axis=0))
    residuals = np.linalg.norm(scale * rotation.apply(scene) + translation - robot, axis=1)
    quat = rotation.as_quat()
    return Registration(scale, quat if quat[3] >= 0 else -quat, translation, residuals)  # w >= 0 reads better


def read_pairs(path: PathLike) -> np.ndarray:
    """(n, 6) pairs of a pairs file (see the module docstring); PairGSError naming the file and
    line for anything else."""
    rows: List[List[float]] = []
    try:
        with open(path, encoding="utf-8") as handle:
            lines = handle.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise PairGSError(f"cannot be read ({getattr(exc, 'strerror', None) or exc})", path) from None
    for number, line in enumerate(lines, 1):
        fields = [field for field in re.split(r"[\s,]+", line.split("#", 1)[0].strip()) if field]
        if not fields:
            continue
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise PairGSError(f"line {number}: not numbers: {line.strip()[:60]!r}", path) from None
        if len(values) != 6 or not np.isfinite(values).all():
            raise PairGSError(f"line {number}: expected 6 finite numbers (scene x y z, robot x y z), "
                              f"got {line.strip()[:60]!r}", path)
        rows.append(values)
    return np.asarray(rows, np.float64).reshape(-1, 6)
