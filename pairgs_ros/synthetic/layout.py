"""The tabletop of ``pairgs synth``: real object meshes placed with contacts, and their entities.

Objects are meshes shipped with ``pybullet_data`` (mug, duck, teddy, bunny, lego, soccer ball,
tray, jenga blocks) plus a camera built from primitives (body, lens and a thin strap lying on
the table), placed on a table with contacts: a brick in the tray, two stacked jenga blocks, the
ball against the teddy. The mug (handle), the duck (head) and the camera (body, lens, strap)
have named parts. The seed jitters positions and turns; the objects are the same every seed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np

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


@dataclass
class Piece:
    """One mesh of the scene with the entity (object or part) its surface belongs to."""

    mesh: object
    entity: int
    color: Tuple[float, float, float]
    textured: bool = False


@dataclass
class Layout:
    """The pieces of one tabletop, its entities, the objects in contact and the plural phrases."""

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
