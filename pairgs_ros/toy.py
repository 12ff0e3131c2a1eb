"""A small generated tabletop made of primitive shapes: for tests, benchmarks and the quick demo.

A table top with a ball, a box, a mug-like cylinder touching the box and a flat book; Gaussians
on their surfaces (see :mod:`pairgs_ros.surface`), a known object label per Gaussian, and
cameras on hemisphere rings looking at the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from .cameras import orbit_cameras, write_cameras_json
from .errors import PairGSError, PathLike
from .scene import Camera, GaussianScene, write_ply
from .surface import concatenate, sample_surface

#: name, shape, size parameters, centre (x, y, z), RGB
TOY_OBJECTS: Tuple[Tuple[str, str, Tuple[float, ...], Tuple[float, float, float], Tuple[float, float, float]], ...] = (
    ("table", "box", (0.9, 0.7, 0.02), (0.0, 0.0, -0.01), (0.55, 0.40, 0.25)),
    ("red ball", "sphere", (0.06,), (-0.2, 0.1, 0.06), (0.85, 0.10, 0.10)),
    ("blue box", "box", (0.12, 0.12, 0.12), (0.05, 0.12, 0.06), (0.10, 0.25, 0.85)),
    ("green mug", "cylinder", (0.045, 0.11), (0.155, 0.12, 0.055), (0.15, 0.70, 0.20)),
    ("book", "box", (0.2, 0.14, 0.03), (0.05, -0.15, 0.015), (0.90, 0.85, 0.70)),
)


@dataclass(frozen=True)
class ToyScene:
    """A generated scene with ground truth.

    Attributes
    ----------
    scene : GaussianScene
    labels : (N,) int32
        Index into ``names`` of the object each Gaussian was sampled on (0 = table).
    names : list of str
    cameras : list of Camera
    """

    scene: GaussianScene
    labels: np.ndarray
    names: List[str]
    cameras: List[Camera]


def _mesh(shape: str, size, center):
    import trimesh

    if shape == "box":
        mesh = trimesh.creation.box(extents=size)
    elif shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=size[0])
    else:
        mesh = trimesh.creation.cylinder(radius=size[0], height=size[1], sections=48)
    mesh.apply_translation(center)
    return mesh


def make_toy_scene(n_gaussians: int = 20000, n_views: int = 24, width: int = 160, height: int = 120,
                   seed: int = 0) -> ToyScene:
    """Generate the toy tabletop; Gaussians are shared among objects by surface area."""
    if n_gaussians < 10 * len(TOY_OBJECTS):
        raise PairGSError(f"n_gaussians must be >= {10 * len(TOY_OBJECTS)}, got {n_gaussians}")
    rng = np.random.default_rng(seed)
    meshes = [_mesh(shape, size, center) for _, shape, size, center, _ in TOY_OBJECTS]
    areas = np.array([mesh.area for mesh in meshes])
    counts = np.maximum(10, np.floor(n_gaussians * areas / areas.sum()).astype(int))
    counts[0] += n_gaussians - counts.sum()
    parts = [sample_surface(mesh, int(count), color, rng).scene
             for mesh, count, (_, _, _, _, color) in zip(meshes, counts, TOY_OBJECTS)]
    labels = np.repeat(np.arange(len(TOY_OBJECTS), dtype=np.int32), counts)
    cameras = orbit_cameras(target=(0.0, 0.0, 0.05), radius=0.9, elevations_deg=(25, 45, 65),
                            count=n_views, width=width, height=height, fov_x_deg=55)
    return ToyScene(scene=concatenate(parts), labels=labels, names=[o[0] for o in TOY_OBJECTS],
                    cameras=cameras)


def write_toy_scene(toy: ToyScene, folder: PathLike) -> None:
    """Write the standard scene layout: point_cloud/iteration_0/point_cloud.ply and cameras.json."""
    import os

    folder = os.fspath(folder)
    write_ply(toy.scene, os.path.join(folder, "point_cloud", "iteration_0", "point_cloud.ply"))
    write_cameras_json(toy.cameras, os.path.join(folder, "cameras.json"))
