"""Gaussians on mesh surfaces, the way a converged 3DGS reconstruction covers them.

The recipe of the toy tabletop and of ``pairgs synth``'s first emulation (v1): area-uniform
samples on the surfaces some training camera sees (ray cast with open3d: a trained
reconstruction has no Gaussians where no camera looked), each Gaussian flat along the surface
normal, its in-plane size set by the sample spacing over the visible area, its colour the
mesh's texture or a base colour with a little variation. Emulation v2 (:mod:`.splats`) samples
and sees the surfaces with the same functions.
"""

from __future__ import annotations

from typing import Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from ..io.scene import SH_C0, GaussianScene, logit

OPACITY = 0.9
#: extent along the normal, as a fraction of the in-plane size
THICKNESS = 0.15


def normal_frames(normals: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) whose local z axis is the given unit normal."""
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normals, helper)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normals, tangent)
    xyzw = Rotation.from_matrix(np.stack([tangent, bitangent, normals], axis=2)).as_quat()
    return xyzw[:, [3, 0, 1, 2]]


def raycaster(meshes: Sequence):
    """An open3d ray-casting scene holding every trimesh of ``meshes``."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32))
    return scene


def visible_points(caster, points: np.ndarray, normals: np.ndarray, centres: np.ndarray,
                   batch: int = 1 << 21) -> np.ndarray:
    """(N,) bool: some camera centre (C, 3) sees the point's front side with nothing in between."""
    import open3d as o3d

    seen = np.zeros(len(points), bool)
    for centre in centres:
        to_camera = centre[None, :] - points
        distance = np.linalg.norm(to_camera, axis=1)
        direction = to_camera / distance[:, None]
        front = (np.einsum("ij,ij->i", direction, normals) > 0.05) & ~seen
        index = np.nonzero(front)[0]
        for start in range(0, len(index), batch):
            chunk = index[start:start + batch]
            origin = points[chunk] + 1e-4 * normals[chunk]
            rays = o3d.core.Tensor(np.hstack([origin, direction[chunk]]).astype(np.float32))
            hit = caster.cast_rays(rays)["t_hit"].numpy()
            seen[chunk[hit >= distance[chunk] - 2e-4]] = True
    return seen


def sample_points(mesh, count: int, rng: np.random.Generator, color=None, color_jitter: float = 0.04
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` area-uniform samples of a trimesh: (points, normals, colours), each (count, 3).

    Colours come from the mesh's texture when ``color`` is None, else ``color`` plus jitter.
    """
    import trimesh

    seed = int(rng.integers(2**31))
    if color is None:
        points, faces, colors = trimesh.sample.sample_surface(mesh, count, sample_color=True, seed=seed)
        colors = np.asarray(colors, np.float64)[:, :3] / 255.0
    else:
        points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
        colors = np.clip(np.asarray(color, np.float64) + rng.normal(0, color_jitter, (count, 3)), 0.02, 0.98)
    return np.asarray(points), np.asarray(mesh.face_normals[faces]), colors


def visible_surface(mesh, count: int, caster, centres: np.ndarray, rng: np.random.Generator, color=None,
                    oversample: int = 3) -> Tuple[GaussianScene, float]:
    """Up to ``count`` Gaussians on the part of ``mesh`` the camera centres see, and their spacing.

    In-plane standard deviation ≈ 0.5 × the sample spacing sqrt(visible area / count), so that
    neighbours overlap like a trained reconstruction's; ``THICKNESS`` × that along the normal.
    """
    points, normals, colors = sample_points(mesh, oversample * count, rng, color)
    visible = np.flatnonzero(visible_points(caster, points, normals, centres))
    keep = visible[:count]
    spacing = float(np.sqrt(mesh.area * len(visible) / len(points) / max(len(keep), 1)))
    in_plane = 0.5 * spacing * rng.uniform(0.8, 1.25, (len(keep), 2))
    scales = np.column_stack([in_plane, THICKNESS * in_plane.mean(axis=1)])
    scene = GaussianScene(means=points[keep], quats=normal_frames(normals[keep]), log_scales=np.log(scales),
                          opacity_logits=np.full(len(keep), logit(OPACITY)),
                          sh=((colors[keep] - 0.5) / SH_C0)[:, None, :])
    return scene, spacing


def concatenate(scenes: Sequence[GaussianScene]) -> GaussianScene:
    """One scene holding all Gaussians of ``scenes`` in order (same SH degree)."""
    scenes = list(scenes)
    return GaussianScene(
        means=np.concatenate([s.means for s in scenes]), quats=np.concatenate([s.quats for s in scenes]),
        log_scales=np.concatenate([s.log_scales for s in scenes]),
        opacity_logits=np.concatenate([s.opacity_logits for s in scenes]),
        sh=np.concatenate([s.sh for s in scenes]))
