"""``pairgs synth``: a tabletop benchmark scene with ground truth, from real object meshes.

The objects and their contacts are :mod:`.layout`'s. Gaussians cover the surfaces a training
camera sees (checked by ray casting with open3d), coloured from the mesh texture where there is
one. With ``gaussian_model`` 1 (v1) they are flat along the normal and sized by the sample
spacing, and a few per cent are boundary noise: larger, semi-transparent Gaussians straddling
contacts and silhouettes; with 2 they are as a trained reconstruction leaves them, in a room
(:mod:`.splats`). Ground truth (per-view object and part maps, per-Gaussian labels) comes
from ray casting the meshes. SAM and CLIP are **emulated** on the true maps (:mod:`.sam_like`,
:mod:`.clip_like`);
every rate is an option of :class:`.options.SynthOptions`.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..errors import PairGSError, PathLike
from ..io.atomic import atomic_path, atomic_write_text
from ..io.cameras.camera import Camera
from ..io.cameras.cameras_json import write_cameras_json
from ..io.cameras.rigs import orbit_cameras
from ..io.features import write_meta, write_view
from ..io.scene import GaussianScene, logit, write_ply
from .clip_like import caption_space, mask_tables
from .layout import NO_LABEL, Layout, build_layout, select_objects
from .options import SynthOptions
from .splats import trained_gaussians
from .sam_like import emulate_sam
from .surface import concatenate, raycaster, visible_surface

# --------------------------------------------------------------------------- Gaussians


def sample_gaussians(layout: Layout, cameras: Sequence[Camera], options: SynthOptions, rng: np.random.Generator):
    """(scene, entity per Gaussian (−1 noise), noise flag): visible-surface Gaussians plus noise
    (``gaussian_model`` 1; model 2 is :func:`.splats.trained_gaussians`)."""
    caster = raycaster([piece.mesh for piece in layout.pieces])
    centres = np.array([c.center for c in cameras[:: max(1, len(cameras) // 16)]])
    n_surface = int(round(options.n_gaussians * (1 - options.noise_fraction)))
    areas = np.array([piece.mesh.area for piece in layout.pieces])
    counts = np.maximum(20, np.round(n_surface * areas / areas.sum()).astype(int))
    parts, entities, spacing_all = [], [], []
    for piece, count in zip(layout.pieces, counts):
        part, spacing = visible_surface(piece.mesh, int(count), caster, centres, rng,
                                        color=None if piece.textured else piece.color)
        parts.append(part)
        entities.append(np.full(len(part), piece.entity, np.int32))
        spacing_all.append(np.full(len(part), spacing))
    surface = concatenate(parts)
    entity = np.concatenate(entities)
    # Boundary noise: larger, semi-transparent Gaussians straddling silhouettes and contacts.
    n_noise = options.n_gaussians - len(surface)
    if n_noise > 0:
        objects = np.nonzero(entity != 0)[0]
        near_table = objects[surface.means[objects, 2] < 0.01]
        pool = np.concatenate([objects, near_table, near_table])  # contacts twice as likely
        pick = pool[rng.integers(len(pool), size=n_noise)]
        size = np.concatenate(spacing_all)[pick][:, None] * rng.uniform(1.5, 3.0, (n_noise, 3))
        offset = rng.normal(0, 0.003, (n_noise, 3))
        quats = rng.normal(size=(n_noise, 4))
        noise = GaussianScene(means=surface.means[pick] + offset,
                              quats=quats / np.linalg.norm(quats, axis=1, keepdims=True), log_scales=np.log(size),
                              opacity_logits=logit(rng.uniform(0.15, 0.4, n_noise)), sh=surface.sh[pick])
        surface = concatenate([surface, noise])
        entity = np.concatenate([entity, np.full(n_noise, NO_LABEL, np.int32)])
    return surface, entity, entity < 0


# --------------------------------------------------------------------------- ground truth


def label_maps(caster, layout: Layout, camera: Camera):
    """(object map, entity map), each (H, W) int32 (−1 background), by ray casting the meshes."""
    import open3d as o3d

    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    directions = np.stack([(xs + 0.5 - camera.cx) / camera.fx, (ys + 0.5 - camera.cy) / camera.fy,
                           np.ones_like(xs, dtype=np.float64)], axis=-1).reshape(-1, 3)
    world = directions @ camera.rotation  # camera-to-world rotation is the transpose
    world /= np.linalg.norm(world, axis=1, keepdims=True)
    origin = np.broadcast_to(camera.center, world.shape)
    hit = caster.cast_rays(o3d.core.Tensor(np.hstack([origin, world]).astype(np.float32)))["geometry_ids"].numpy()
    piece_entity = np.array([piece.entity for piece in layout.pieces] + [NO_LABEL], np.int32)
    valid = hit < len(layout.pieces)
    entity = np.where(valid, piece_entity[np.where(valid, hit, len(layout.pieces)).astype(np.int64)], NO_LABEL)
    parent = np.array([e.parent if e.parent >= 0 else e.id for e in layout.entities] + [NO_LABEL], np.int32)
    objects = np.where(entity >= 0, parent[entity], NO_LABEL)
    return objects.reshape(camera.height, camera.width).astype(np.int32), \
        entity.reshape(camera.height, camera.width).astype(np.int32)

# --------------------------------------------------------------------------- writing a scene

#: paraphrases that differ from every caption (queries of kind "paraphrase")
PARAPHRASES = {"mug": "a cup for coffee", "duck": "a bath toy bird", "teddy bear": "a stuffed animal",
               "soccer ball": "a ball for kicking", "bunny": "a rabbit figurine", "tray": "a flat dish",
               "lego brick": "a plastic building block", "camera": "a device for taking photos"}


#: objects no generated scene holds (queries of kind "absent": the right answer selects nothing);
#: common tabletop things, some far from every object here, some near one (a spoon, a wine glass)
ABSENT = ("banana", "screwdriver", "a red apple", "a pair of scissors", "a water bottle", "a spoon", "a wine glass",
          "a laptop", "a toothbrush", "a potted plant")


def _queries(layout: Layout) -> List[Dict]:
    queries = []
    placed = {piece.entity for piece in layout.pieces} | {e.parent for e in layout.entities
                                                           if e.id in {p.entity for p in layout.pieces}}
    for e in layout.entities:
        if e.name in ("table", "jenga block") or e.id not in placed:
            continue
        kind = "part" if e.parent >= 0 else "object"
        queries.append({"text": e.name, "targets": [e.id], "kind": kind})
        if e.name in PARAPHRASES:
            queries.append({"text": PARAPHRASES[e.name], "targets": [e.id], "kind": "paraphrase"})
    for text, targets in layout.plural.items():
        queries.append({"text": text, "targets": list(targets), "kind": "plural"})
    queries += [{"text": text, "targets": [], "kind": "absent"} for text in ABSENT]
    return queries


def generate(out: PathLike, seed: int = 0, options: Optional[SynthOptions] = None, encoder=None,
             force: bool = False) -> Dict:
    """Write a benchmark scene to ``out``; returns a summary. Deterministic for a seed."""
    from ..encoders import make_encoder

    options = options or SynthOptions()
    out = os.fspath(out)
    if not 0 <= int(seed) < 2**31:
        raise PairGSError(f"seed {seed} is out of range 0..2^31-1")
    if os.path.exists(out):
        if not force:
            raise PairGSError("output folder exists (use --force to replace it)", out)
        shutil.rmtree(out)
    rng = np.random.default_rng(seed)
    level_rng = np.random.default_rng([seed, 1])
    layout = select_objects(build_layout(rng), options.objects)
    cameras = orbit_cameras((0.0, 0.0, 0.05), 1.0, (25, 45, 65), options.train_views, options.width, options.height,
                            fov_x_deg=55, prefix="train")
    eval_cameras = orbit_cameras((0.0, 0.0, 0.05), 0.95, (35, 55), options.eval_views, options.width, options.height,
                                 fov_x_deg=55, prefix="eval", phase_deg=17) if options.eval_views else []
    sample = trained_gaussians if options.gaussian_model == 2 else sample_gaussians
    scene, entity, noise = sample(layout, cameras, options, rng)
    # the room never hides an object from a camera inside it: the label maps need only the objects
    caster = raycaster([piece.mesh for piece in layout.pieces])
    encoder = encoder or make_encoder("minilm")
    space = caption_space(layout, encoder, options)
    write_ply(scene, os.path.join(out, "point_cloud", "iteration_0", "point_cloud.ply"))
    write_cameras_json(cameras, os.path.join(out, "cameras.json"))
    features_dir = os.path.join(out, "language_features")
    for camera in cameras:
        objects, entities = label_maps(caster, layout, camera)
        levels = emulate_sam(objects, entities, layout, options, rng, level_rng)
        segments, rows = mask_tables(levels, entities, space, [rng] + 3 * [level_rng], options)
        write_view(features_dir, camera.name, segments, rows)
    write_meta(features_dir, encoder.name, encoder.dim)
    gt = os.path.join(out, "gt")
    parent = np.array([e.parent if e.parent >= 0 else e.id for e in layout.entities], np.int32)
    os.makedirs(gt, exist_ok=True)
    with atomic_path(os.path.join(gt, "gaussians.npz")) as tmp:
        np.savez_compressed(tmp, entity=entity, object=np.where(entity >= 0, parent[np.maximum(entity, 0)], NO_LABEL),
                            noise=noise)
    if eval_cameras:
        write_cameras_json(eval_cameras, os.path.join(gt, "eval_cameras.json"))
    for camera in eval_cameras:
        objects, entities = label_maps(caster, layout, camera)
        with atomic_path(os.path.join(gt, f"{camera.name}.npz")) as tmp:
            np.savez_compressed(tmp, object=objects, entity=entities)
    atomic_write_text(os.path.join(gt, "entities.json"), json.dumps([asdict(e) for e in layout.entities], indent=1))
    queries = _queries(layout)
    atomic_write_text(os.path.join(out, "queries.json"), json.dumps(queries, indent=1))
    atomic_write_text(os.path.join(gt, "options.json"), json.dumps({"seed": int(seed), **asdict(options)}, indent=1))
    return {"out": out, "gaussians": len(scene), "noise": int(noise.sum()), "train_views": len(cameras),
            "eval_views": len(eval_cameras), "entities": len(layout.entities), "queries": len(queries)}
