"""``pairgs synth``: a tabletop benchmark scene with ground truth, from real object meshes.

Objects are meshes shipped with ``pybullet_data`` (mug, duck, teddy, bunny, lego, soccer ball,
tray, jenga blocks) plus a camera built from primitives (body, lens and a thin strap lying on
the table), placed on a table with contacts: a brick in the tray, two stacked jenga blocks, the
ball against the teddy. The mug (handle), the duck (head) and the camera (body, lens, strap)
have named parts.

Gaussians cover the surfaces a training camera sees (checked by ray casting with open3d), flat
along the normal and sized by the sample spacing, coloured from the mesh texture where there is
one; a few per cent are boundary noise: larger, semi-transparent Gaussians straddling contacts
and silhouettes, as trained reconstructions have. Ground truth (per-view object and part maps,
per-Gaussian labels) comes from ray casting the meshes.

What is **emulated**: SAM and CLIP. Masks are the true regions with view inconsistency (parts
split off in some views, touching objects merged in others, 1–2 px boundary jitter, small objects
missed, pixels with no mask); a mask's feature is the MiniLM embedding of one of its object's (or
part's) captions plus view-dependent noise. Every rate is an option of :class:`SynthOptions`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from ..io.atomic import atomic_path, atomic_write_text
from ..io.cameras.camera import Camera
from ..io.cameras.cameras_json import write_cameras_json
from ..io.cameras.rigs import orbit_cameras
from ..io.features import write_meta, write_view
from ..io.scene import GaussianScene, logit, write_ply
from .surface import concatenate, raycaster, visible_surface

NO_LABEL = -1
#: the objects of the layout (the table is always there)
OBJECT_NAMES = ("mug", "duck", "teddy bear", "soccer ball", "bunny", "tray", "lego brick", "jenga block", "camera")


@dataclass(frozen=True)
class Entity:
    """An object or a part: ``id`` indexes the label maps; parts name their ``parent`` object."""

    id: int
    name: str
    captions: Tuple[str, ...]
    parent: int = -1


@dataclass(frozen=True)
class SynthOptions:
    """Generator knobs (defaults: the benchmark's). A change of a default of the emulation
    (the rates and noise below) needs a written reason in docs/eval/emulation.md."""

    n_gaussians: int = 200_000
    train_views: int = 100
    eval_views: int = 8
    width: int = 320
    height: int = 240
    noise_fraction: float = 0.03
    part_split_rate: float = 0.3     # views where an object's parts get masks of their own
    merge_rate: float = 0.2          # views where touching objects share one mask
    jitter_px: int = 2               # boundary jitter, up to this many pixels
    small_px: int = 60               # masks smaller than this ...
    miss_rate: float = 0.5           # ... are missed at this rate
    no_mask_rate: float = 0.02       # share of pixels left without a mask (in blobs)
    feature_noise: float = 0.08      # view-dependent noise on mask features
    objects: Tuple[str, ...] = ()    # objects to place (their parts come along); empty: all

    @classmethod
    def from_json(cls, path: PathLike, **overrides) -> "SynthOptions":
        """Options from a JSON object of field values (``pairgs synth --options``); unknown fields
        and values of the wrong type are errors naming them. ``overrides`` win over the file."""
        try:
            with open(path, encoding="utf-8") as handle:
                values = json.load(handle)
        except FileNotFoundError:
            raise PairGSError("no such file", path) from None
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise PairGSError(f"not valid JSON ({type(exc).__name__})", path) from None
        if not isinstance(values, dict):
            raise PairGSError("expected a JSON object of SynthOptions fields", path)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(fields))
        if unknown:
            raise PairGSError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(fields)}", path)
        for name, value in values.items():
            default = getattr(cls, name) if name != "objects" else ()
            if name == "objects":
                if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                    raise PairGSError("option objects must be a list of names", path)
                values[name] = tuple(value)
            elif isinstance(default, bool) or not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or (isinstance(default, int) and not isinstance(value, int)):
                raise PairGSError(f"option {name}={value!r}: expected {type(default).__name__}", path)
        return cls(**{**values, **overrides})

    def __post_init__(self):
        unknown = sorted(set(self.objects) - set(OBJECT_NAMES))
        if unknown:
            raise PairGSError(f"unknown object name(s) {', '.join(unknown)}; known: {', '.join(OBJECT_NAMES)}")
        if not 10_000 <= self.n_gaussians <= 5_000_000:
            raise PairGSError(f"size {self.n_gaussians} Gaussians is out of range 10000..5000000")
        if not (1 <= self.train_views <= 1000 and 0 <= self.eval_views <= 100):
            raise PairGSError("views out of range: train 1..1000, eval 0..100")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise PairGSError("image size out of range 16..4096")
        for name in ("noise_fraction", "part_split_rate", "merge_rate", "miss_rate", "no_mask_rate"):
            if not 0 <= getattr(self, name) <= 1:
                raise PairGSError(f"{name} must lie in [0, 1]")


def _pybullet_mesh(relative: str):
    import pybullet_data
    import trimesh

    path = os.path.join(pybullet_data.getDataPath(), relative)
    mesh = trimesh.load(path, force="mesh", process=False)
    return mesh


def _place(mesh, size: float, rotation_deg: float, position, up_fix=None):
    """Scale ``mesh`` to a largest extent ``size``, stand it on z = position[2], turn it about z."""
    import trimesh

    mesh = mesh.copy()
    if up_fix is not None:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(up_fix[0]), up_fix[1]))
    mesh.apply_scale(size / max(mesh.extents))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(rotation_deg), [0, 0, 1]))
    low, high = mesh.bounds
    mesh.apply_translation([position[0] - (low[0] + high[0]) / 2, position[1] - (low[1] + high[1]) / 2,
                            position[2] - low[2]])
    return mesh


# --------------------------------------------------------------------------- the scene layout


@dataclass
class Piece:
    """One mesh of the scene with the entity (object or part) its surface belongs to."""

    mesh: object
    entity: int
    color: Tuple[float, float, float]
    textured: bool = False


@dataclass
class Layout:
    pieces: List[Piece]
    entities: List[Entity]
    touching: List[Tuple[int, int]]  # object ids in contact (for merged masks)
    plural: Dict[str, List[int]] = field(default_factory=dict)


def select_objects(layout: Layout, names: Sequence[str]) -> Layout:
    """The layout with only the table and the named objects (with their parts)."""
    if not names:
        return layout
    keep_objects = {e.id for e in layout.entities if e.parent < 0 and (e.name in names or e.name == "table")}
    keep = {e.id for e in layout.entities if e.id in keep_objects or e.parent in keep_objects}
    root = {e.id: (e.parent if e.parent >= 0 else e.id) for e in layout.entities}
    return Layout(pieces=[p for p in layout.pieces if p.entity in keep], entities=layout.entities,
                  touching=[(a, b) for a, b in layout.touching if a in keep and b in keep],
                  plural={text: ids for text, ids in layout.plural.items() if all(root[i] in keep_objects for i in ids)})


def build_layout(rng: np.random.Generator) -> Layout:
    """The tabletop: the same objects every seed, positions and turns jittered by the seed."""
    import trimesh

    entities: List[Entity] = []

    def entity(name, captions, parent=-1):
        entities.append(Entity(len(entities), name, tuple(captions), parent))
        return len(entities) - 1

    def jitter(x, y, amount=0.02):
        return x + rng.uniform(-amount, amount), y + rng.uniform(-amount, amount)

    pieces: List[Piece] = []
    table = entity("table", ["table", "a wooden table top", "a brown desk surface"])
    top = trimesh.creation.box(extents=(1.0, 0.7, 0.03))
    top.apply_translation([0, 0, -0.015])
    pieces.append(Piece(top, table, (0.55, 0.40, 0.26)))

    mug = entity("mug", ["mug", "a white coffee mug", "a ceramic cup"])
    handle = entity("mug handle", ["mug handle", "the handle of the mug", "a curved grip"], parent=mug)
    mesh = _place(_pybullet_mesh("objects/mug.obj"), 0.11, rng.uniform(0, 360), (*jitter(-0.3, 0.18), 0.0))
    centre = mesh.bounds.mean(axis=0)
    radial = np.linalg.norm(mesh.triangles_center[:, :2] - centre[:2], axis=1)
    body_radius = np.percentile(radial, 60)
    is_handle = radial > body_radius * 1.15
    pieces.append(Piece(mesh.submesh([np.nonzero(~is_handle)[0]], append=True), mug, (0.92, 0.92, 0.88)))
    pieces.append(Piece(mesh.submesh([np.nonzero(is_handle)[0]], append=True), handle, (0.90, 0.90, 0.86)))

    duck = entity("duck", ["duck", "a yellow rubber duck", "a toy duck"])
    head = entity("duck head", ["duck head", "the head of the duck", "a duck's beak and eyes"], parent=duck)
    mesh = _place(_pybullet_mesh("duck.obj"), 0.12, rng.uniform(0, 360), (*jitter(-0.05, 0.2), 0.0), up_fix=(90, [1, 0, 0]))
    height = mesh.triangles_center[:, 2]
    is_head = height > mesh.bounds[0, 2] + 0.62 * mesh.extents[2]
    pieces.append(Piece(mesh.submesh([np.nonzero(~is_head)[0]], append=True), duck, (0.95, 0.80, 0.10)))
    pieces.append(Piece(mesh.submesh([np.nonzero(is_head)[0]], append=True), head, (0.95, 0.75, 0.10)))

    teddy = entity("teddy bear", ["teddy bear", "a brown plush teddy", "a soft toy bear"])
    mesh = _place(_pybullet_mesh("teddy2_VHACD_CHs.obj"), 0.16, rng.uniform(0, 360), (*jitter(0.22, 0.18), 0.0))
    pieces.append(Piece(mesh, teddy, (0.50, 0.32, 0.18)))
    ball = entity("soccer ball", ["soccer ball", "a black and white football", "a round ball"])
    x = mesh.bounds[0, 0] - 0.05  # touching the teddy's left side
    pieces.append(Piece(_place(_pybullet_mesh("soccerball.obj"), 0.1, 0, (x, mesh.bounds.mean(0)[1], 0.0)), ball,
                        (0.9, 0.9, 0.9)))

    bunny = entity("bunny", ["bunny", "a white ceramic rabbit", "a small rabbit statue"])
    pieces.append(Piece(_place(_pybullet_mesh("bunny.obj"), 0.12, rng.uniform(0, 360), (*jitter(0.35, -0.05), 0.0)),
                        bunny, (0.85, 0.83, 0.80)))

    tray = entity("tray", ["tray", "a shallow serving tray", "a grey plastic tray"])
    tray_mesh = _place(_pybullet_mesh("tray/tray_textured2.obj"), 0.3, rng.uniform(-10, 10), (*jitter(0.05, -0.15), 0.0))
    pieces.append(Piece(tray_mesh, tray, (0.35, 0.35, 0.40)))
    lego = entity("lego brick", ["lego brick", "a small red toy brick", "a red block with studs"])
    floor = tray_mesh.bounds[0, 2] + 0.02 * tray_mesh.extents[2] / 0.27  # the tray's floor plate
    pieces.append(Piece(_place(_pybullet_mesh("lego/lego.obj"), 0.06, rng.uniform(0, 360),
                               (*tray_mesh.bounds.mean(0)[:2], floor)), lego, (0.85, 0.1, 0.1)))

    blocks = []
    x, y = jitter(-0.3, -0.15)
    turn = rng.uniform(0, 180)
    for level in range(2):
        block = entity("jenga block", ["jenga block", "a wooden block", "a small wooden plank"])
        mesh = trimesh.creation.box(extents=(0.075, 0.025, 0.015))
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(turn + 25 * level), [0, 0, 1]))
        mesh.apply_translation([x, y, 0.0075 + 0.015 * level])
        pieces.append(Piece(mesh, block, (0.80, 0.62, 0.40)))
        blocks.append(block)

    camera = entity("camera", ["camera", "a black photo camera", "a compact camera"])
    body = entity("camera body", ["camera body", "the body of the camera", "a black box"], parent=camera)
    lens = entity("camera lens", ["camera lens", "the lens of the camera", "a round black lens"], parent=camera)
    strap = entity("camera strap", ["camera strap", "the strap of the camera", "a thin black strap"], parent=camera)
    cx, cy = jitter(-0.1, -0.05)
    box = trimesh.creation.box(extents=(0.12, 0.05, 0.075))
    box.apply_translation([cx, cy, 0.0375])
    cylinder = trimesh.creation.cylinder(radius=0.028, height=0.05, sections=40)
    cylinder.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    cylinder.apply_translation([cx, cy - 0.05, 0.04])
    ring = trimesh.creation.torus(major_radius=0.09, minor_radius=0.006)
    ring.apply_scale([1.0, 0.6, 0.4])
    ring.apply_translation([cx + 0.02, cy + 0.08, 0.0024])  # lying flat on the table, touching the body
    pieces += [Piece(box, body, (0.12, 0.12, 0.13)), Piece(cylinder, lens, (0.05, 0.05, 0.06)),
               Piece(ring, strap, (0.20, 0.18, 0.16))]

    for piece in pieces:  # colours come from the texture where the mesh has one
        piece.textured = type(piece.mesh.visual).__name__ == "TextureVisuals"
    touching = [(lego, tray), (blocks[0], blocks[1]), (ball, teddy), (strap, body)]
    return Layout(pieces=pieces, entities=entities, touching=touching,
                  plural={"jenga blocks": blocks})


# --------------------------------------------------------------------------- Gaussians


def sample_gaussians(layout: Layout, cameras: Sequence[Camera], options: SynthOptions, rng: np.random.Generator):
    """(scene, entity per Gaussian (−1 noise), noise flag): visible-surface Gaussians plus noise."""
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
    return surface, entity, caster


# --------------------------------------------------------------------------- ground truth and masks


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


def _jitter(labels, max_px, rng):
    """Move every region's boundary by up to ``max_px`` pixels (grow or shrink at random)."""
    from scipy import ndimage

    out = labels.copy()
    for value in np.unique(labels):
        if value < 0 or max_px <= 0:
            continue
        region = labels == value
        steps = int(rng.integers(1, max_px + 1))
        if rng.uniform() < 0.5:
            out[ndimage.binary_dilation(region, iterations=steps) & (out == labels)] = value
        else:
            out[region & ~ndimage.binary_erosion(region, iterations=steps)] = NO_LABEL
    return out


def _imperfect(labels, options: SynthOptions, rng):
    """SAM's flaws on one level's map: boundaries moved, small masks missed, blobs without a mask."""
    from scipy import ndimage

    labels = _jitter(labels, options.jitter_px, rng)
    for value in np.unique(labels):
        if value >= 0 and (labels == value).sum() < options.small_px and rng.uniform() < options.miss_rate:
            labels[labels == value] = NO_LABEL
    if options.no_mask_rate > 0:
        seeds = rng.uniform(size=labels.shape) < options.no_mask_rate / 25.0
        labels[ndimage.binary_dilation(seeds, iterations=2)] = NO_LABEL
    return labels


def emulate_sam(objects, entities, layout: Layout, options: SynthOptions, rng, level_rng):
    """The four SAM levels (default, s, m, l) of one view as entity-tuple maps: each mask is the
    tuple of entities it covers, so that merged masks can get mixed features.

    Every level gets the same flaws (:func:`_imperfect`); those of levels s, m and l are drawn from
    ``level_rng``, so that what they draw never changes the default level (the one PairGS uses).
    """
    has_parts = {e.parent for e in layout.entities if e.parent >= 0}
    part_of = {e.id: e.parent for e in layout.entities if e.parent >= 0}
    # level s: parts on their own; m: objects; l: touching objects merged
    level_s, level_m = entities.copy(), objects.copy()
    level_l = objects.copy()
    for a, b in layout.touching:
        a, b = part_of.get(a, a), part_of.get(b, b)
        if a != b:
            level_l[level_l == b] = a
    # default: objects, with parts split off and touching objects merged in some views
    default = objects.copy()
    for obj in has_parts:
        if rng.uniform() < options.part_split_rate:
            default = np.where(objects == obj, entities, default)
    for a, b in layout.touching:
        a, b = part_of.get(a, a), part_of.get(b, b)
        if a != b and rng.uniform() < options.merge_rate:
            default[default == b] = a
    default = _imperfect(default, options, rng)
    return [default] + [_imperfect(level, options, level_rng) for level in (level_s, level_m, level_l)]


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


def _mask_tables(levels, entities, entity_features, rngs, noise):
    """Global-index segments (4, H, W) and feature rows for the four levels of one view, the
    features of level l drawn from ``rngs[l]``.

    A mask's feature mixes the caption embeddings of the true entities under it (by pixel
    share, those covering at least 10 %), as CLIP on a crop of merged objects would: one
    random caption each, plus view-dependent noise.
    """
    segments = np.full((4,) + levels[0].shape, -1, np.int32)
    rows = []
    for level, (labels, rng) in enumerate(zip(levels, rngs)):
        for value in np.unique(labels):
            if value < 0:
                continue
            region = labels == value
            truth, count = np.unique(entities[region], return_counts=True)
            share = np.where(truth >= 0, count, 0) / max(count[truth >= 0].sum(), 1)
            dim = next(iter(entity_features.values())).shape[1]
            feature = rng.normal(0, noise, dim)
            for entity, weight in zip(truth, share):
                if entity >= 0 and weight >= 0.1:
                    captions = entity_features[int(entity)]
                    feature += weight * captions[rng.integers(len(captions))]
            segments[level][region] = len(rows)
            rows.append(feature / np.linalg.norm(feature))
    return segments, np.array(rows, np.float32).reshape(len(rows), -1)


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
    scene, entity, caster = sample_gaussians(layout, cameras, options, rng)
    encoder = encoder or make_encoder("minilm")
    entity_features = {e.id: encoder.encode(list(e.captions)) for e in layout.entities}
    write_ply(scene, os.path.join(out, "point_cloud", "iteration_0", "point_cloud.ply"))
    write_cameras_json(cameras, os.path.join(out, "cameras.json"))
    features_dir = os.path.join(out, "language_features")
    for camera in cameras:
        objects, entities = label_maps(caster, layout, camera)
        levels = emulate_sam(objects, entities, layout, options, rng, level_rng)
        segments, rows = _mask_tables(levels, entities, entity_features, [rng] + 3 * [level_rng],
                                      options.feature_noise)
        write_view(features_dir, camera.name, segments, rows)
    write_meta(features_dir, encoder.name, encoder.dim)
    gt = os.path.join(out, "gt")
    parent = np.array([e.parent if e.parent >= 0 else e.id for e in layout.entities], np.int32)
    os.makedirs(gt, exist_ok=True)
    with atomic_path(os.path.join(gt, "gaussians.npz")) as tmp:
        np.savez_compressed(tmp, entity=entity, object=np.where(entity >= 0, parent[np.maximum(entity, 0)], NO_LABEL),
                            noise=entity < 0)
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
    return {"out": out, "gaussians": len(scene), "noise": int((entity < 0).sum()), "train_views": len(cameras),
            "eval_views": len(eval_cameras), "entities": len(layout.entities), "queries": len(queries)}
