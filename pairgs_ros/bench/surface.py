"""Gaussians sampled on mesh surfaces, the way a converged 3DGS reconstruction covers them.

Used by the generated scenes (tests, benchmarks, the demo): area-uniform samples, each Gaussian
flat along the surface normal, its in-plane size set by the sample spacing, its colour the
object's with a little variation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..io.scene import SH_C0, GaussianScene


@dataclass(frozen=True)
class SurfaceSamples:
    """Gaussians on one surface and the faces they came from."""

    scene: GaussianScene
    face_index: np.ndarray  # (N,) int64


def normal_frames(normals: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) whose local z axis is the given unit normal."""
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normals, helper)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normals, tangent)
    xyzw = Rotation.from_matrix(np.stack([tangent, bitangent, normals], axis=2)).as_quat()
    return xyzw[:, [3, 0, 1, 2]]


def sample_surface(mesh, count: int, color, rng: np.random.Generator, color_jitter: float = 0.04,
                   opacity: float = 0.9, thickness: float = 0.15) -> SurfaceSamples:
    """``count`` Gaussians area-uniformly on a trimesh ``mesh``.

    In-plane standard deviation ≈ 0.5 × the mean sample spacing sqrt(area / count), so that
    neighbours overlap like a trained reconstruction's; ``thickness`` × that along the normal.
    """
    import trimesh

    points, faces = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(2**31)))
    normals = mesh.face_normals[faces]
    spacing = np.sqrt(mesh.area / max(count, 1))
    in_plane = 0.5 * spacing * rng.uniform(0.8, 1.25, size=(count, 2))
    scales = np.column_stack([in_plane, thickness * in_plane.mean(axis=1)])
    colors = np.clip(np.asarray(color, dtype=np.float64) + rng.normal(0, color_jitter, (count, 3)), 0.02, 0.98)
    scene = GaussianScene(
        means=points, quats=normal_frames(normals), log_scales=np.log(scales),
        opacity_logits=np.full(count, np.log(opacity / (1 - opacity))),
        sh=((colors - 0.5) / SH_C0)[:, None, :])
    return SurfaceSamples(scene=scene, face_index=np.asarray(faces, dtype=np.int64))


def concatenate(scenes) -> GaussianScene:
    """One scene holding all Gaussians of ``scenes`` in order (same SH degree)."""
    scenes = list(scenes)
    return GaussianScene(
        means=np.concatenate([s.means for s in scenes]), quats=np.concatenate([s.quats for s in scenes]),
        log_scales=np.concatenate([s.log_scales for s in scenes]),
        opacity_logits=np.concatenate([s.opacity_logits for s in scenes]),
        sh=np.concatenate([s.sh for s in scenes]))
