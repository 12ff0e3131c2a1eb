"""Synthetic camera rigs: a camera looking at a point, and rings of cameras around a scene (for
rendering views of a splat that came without cameras, and for generated scenes)."""

from __future__ import annotations

from typing import List, Sequence

import numpy as np

from ...errors import PairGSError
from .camera import Camera, rigid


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
    return rigid(camera_to_world.T, -camera_to_world.T @ eye)


def rotation_from_z(up) -> np.ndarray:
    """(3, 3) rotation taking +z to the unit vector ``up`` (the identity for +z, exactly)."""
    up = np.asarray(up, dtype=np.float64)
    cosine = float(up[2])
    if cosine < -1 + 1e-12:  # -z: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross([0.0, 0.0, 1.0], up)
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + cross + cross @ cross / (1.0 + cosine)  # Rodrigues' formula


def orbit_cameras(target, radius: float, elevations_deg: Sequence[float], count: int, width: int,
                  height: int, fov_x_deg: float = 60.0, prefix: str = "view", phase_deg: float = 0.0,
                  up=(0.0, 0.0, 1.0)) -> List[Camera]:
    """``count`` cameras spread over rings of a hemisphere around ``target``, all looking at it.

    Ring ``r`` sits at ``elevations_deg[r]`` above the plane normal to ``up`` (a unit vector) and
    holds a share of the cameras proportional to its circumference; azimuths are offset between
    rings so that views do not line up. Image up is ``up``.
    """
    if count < 1 or not elevations_deg:
        raise PairGSError("orbit_cameras needs count >= 1 and at least one elevation")
    turn = rotation_from_z(up)
    weights = np.cos(np.radians(elevations_deg))
    per_ring = np.floor(count * weights / weights.sum()).astype(int)
    per_ring[np.argsort(-weights)[: count - per_ring.sum()]] += 1
    focal = 0.5 * width / np.tan(np.radians(fov_x_deg) / 2)
    cameras, target = [], np.asarray(target, dtype=np.float64)
    for ring, (elevation, n) in enumerate(zip(np.radians(elevations_deg), per_ring)):
        for k in range(n):
            azimuth = 2 * np.pi * k / n + np.radians(phase_deg) + ring * 0.7
            eye = target + radius * turn @ np.array([np.cos(elevation) * np.cos(azimuth),
                                                     np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
            cameras.append(Camera(world_to_camera=look_at(eye, target, up), fx=focal, fy=focal, cx=width / 2,
                                  cy=height / 2, width=width, height=height,
                                  name=f"{prefix}_{len(cameras):04d}"))
    return cameras
