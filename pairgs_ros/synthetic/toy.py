"""A small generated tabletop made of primitive shapes: for tests, benchmarks and the quick demo.

A table top with a ball, a box, a mug-like cylinder touching the box and a flat book; Gaussians
on their visible surfaces (see :mod:`.surface`), a known object label per Gaussian, and
cameras on hemisphere rings looking at the table.

The mug has a part, its handle. Its language features stand in for SAM + CLIP in the simplest
way: each view's masks are the true object regions (the box and the mug touching it merge into
one mask in every ``merge_every``-th view; the handle is its own mask in one view of four and
part of the mug's in the rest), and a mask's feature is a text embedding of one of its
object's captions plus a little noise. The realistic benchmark generator is ``pairgs synth``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from ..io.cameras.camera import Camera
from ..io.cameras.cameras_json import write_cameras_json
from ..io.cameras.rigs import orbit_cameras
from ..io.features import write_meta, write_view
from ..io.scene import GaussianScene, write_ply
from .surface import concatenate, raycaster, visible_surface

#: captions per object; the first is its name
TOY_CAPTIONS = {
    "table": ("table", "a wooden table top"),
    "red ball": ("red ball", "a small red sphere"),
    "blue box": ("blue box", "a blue cube"),
    "green mug": ("green mug", "a green cup"),
    "book": ("book", "a closed book lying flat"),
    "mug handle": ("mug handle", "a curved handle"),
}

#: name, shape, size parameters, centre (x, y, z), RGB
TOY_OBJECTS: Tuple[Tuple[str, str, Tuple[float, ...], Tuple[float, float, float], Tuple[float, float, float]], ...] = (
    ("table", "box", (0.9, 0.7, 0.02), (0.0, 0.0, -0.01), (0.55, 0.40, 0.25)),
    ("red ball", "sphere", (0.06,), (-0.2, 0.1, 0.06), (0.85, 0.10, 0.10)),
    ("red ball", "sphere", (0.05,), (-0.3, -0.12, 0.05), (0.80, 0.12, 0.08)),  # a second one, for plurals
    ("blue box", "box", (0.12, 0.12, 0.12), (0.05, 0.12, 0.06), (0.10, 0.25, 0.85)),
    ("green mug", "cylinder", (0.045, 0.11), (0.155, 0.12, 0.055), (0.15, 0.70, 0.20)),
    ("book", "box", (0.2, 0.14, 0.03), (0.05, -0.15, 0.015), (0.90, 0.85, 0.70)),
    # a part: a ring standing on the mug's free side (its inner half hidden inside the mug)
    ("mug handle", "torus", (0.028, 0.008), (0.205, 0.12, 0.06), (0.15, 0.55, 0.20)),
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
        One per object; two objects share the name "red ball".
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
    elif shape == "torus":
        mesh = trimesh.creation.torus(major_radius=size[0], minor_radius=size[1])
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    elif shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=size[0])
    else:
        mesh = trimesh.creation.cylinder(radius=size[0], height=size[1], sections=48)
    mesh.apply_translation(center)
    return mesh


def make_toy_scene(n_gaussians: int = 20000, n_views: int = 24, width: int = 160, height: int = 120,
                   seed: int = 0) -> ToyScene:
    """Generate the toy tabletop; Gaussians are shared among objects by surface area and placed
    only on surfaces some camera sees (the ray-cast recipe of :mod:`.surface`)."""
    if n_gaussians < 10 * len(TOY_OBJECTS):
        raise PairGSError(f"n_gaussians must be >= {10 * len(TOY_OBJECTS)}, got {n_gaussians}")
    rng = np.random.default_rng(seed)
    meshes = [_mesh(shape, size, center) for _, shape, size, center, _ in TOY_OBJECTS]
    cameras = orbit_cameras(target=(0.0, 0.0, 0.05), radius=0.9, elevations_deg=(25, 45, 65),
                            count=n_views, width=width, height=height, fov_x_deg=55)
    caster = raycaster(meshes)
    centres = np.array([camera.center for camera in cameras])
    areas = np.array([mesh.area for mesh in meshes])
    counts = np.maximum(10, np.floor(n_gaussians * areas / areas.sum()).astype(int))
    counts[0] += n_gaussians - counts.sum()
    parts = [visible_surface(mesh, int(count), caster, centres, rng, color=TOY_OBJECTS[index][4])[0]
             for index, (mesh, count) in enumerate(zip(meshes, counts))]
    labels = np.repeat(np.arange(len(TOY_OBJECTS), dtype=np.int32), [len(p) for p in parts])
    return ToyScene(scene=concatenate(parts), labels=labels, names=[o[0] for o in TOY_OBJECTS], cameras=cameras)


def toy_masks(toy: ToyScene, merge_every: int = 4):
    """Per view the (H, W) mask-label map seen by the camera (−1 background) and whether the box
    and the mug were merged into one mask in it (the handle is its own mask in one view of four)."""
    from ..raster import prepare, view_stats

    prepared = prepare(toy.scene, "cpu")
    box, mug, handle = (toy.names.index(name) for name in ("blue box", "green mug", "mug handle"))
    out = []
    for v, camera in enumerate(toy.cameras):
        ids = view_stats(prepared, camera).id_map
        labels = np.where(ids >= 0, toy.labels[np.maximum(ids, 0)], -1)
        if v % 4 != 1:  # SAM's whole-object masks mostly include the handle
            labels = np.where(labels == handle, mug, labels)
        merged = merge_every > 0 and v % merge_every == merge_every - 1
        if merged:
            labels = np.where(np.isin(labels, [mug, handle]), box, labels)
        out.append((labels, merged))
    return out


def write_toy_scene(toy: ToyScene, folder: PathLike, encoder=None, merge_every: int = 4, noise: float = 0.05,
                    seed: int = 0) -> None:
    """Write the standard scene layout: point_cloud/iteration_0/point_cloud.ply and cameras.json,
    and with a text ``encoder`` also language_features/ (all four SAM levels alike) + meta.json."""
    folder = os.fspath(folder)
    write_ply(toy.scene, os.path.join(folder, "point_cloud", "iteration_0", "point_cloud.ply"))
    write_cameras_json(toy.cameras, os.path.join(folder, "cameras.json"))
    if encoder is None:
        return
    rng = np.random.default_rng(seed)
    captions = [TOY_CAPTIONS[name] for name in toy.names]
    embeddings = [encoder.encode(list(c)) for c in captions]
    features_dir = os.path.join(folder, "language_features")
    box, mug = toy.names.index("blue box"), toy.names.index("green mug")
    for camera, (labels, merged) in zip(toy.cameras, toy_masks(toy, merge_every)):
        present = [int(x) for x in np.unique(labels) if x >= 0]
        rows = []
        for label in present:
            feature = embeddings[label][rng.integers(len(captions[label]))]
            if merged and label == box:
                feature = feature + embeddings[mug][0]
            feature = feature + rng.normal(0, noise, feature.shape)
            rows.append(feature / np.linalg.norm(feature))
        index = np.full(len(toy.names), -1, np.int64)
        index[present] = np.arange(len(present))
        segments = np.where(labels >= 0, index[np.maximum(labels, 0)], -1)
        write_view(features_dir, camera.name, np.repeat(segments[None], 4, axis=0),
                   np.array(rows, np.float32).reshape(len(rows), -1))
    write_meta(features_dir, encoder.name, encoder.dim)
