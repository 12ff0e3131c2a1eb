"""Gaussians as a trained 3DGS reconstruction leaves them (emulation v2 of ``pairgs synth``).

Optimisation densifies where the images have detail and leaves flat uniform surfaces to few,
large Gaussians; it ends with Gaussians of one to two orders of magnitude of size, of varied
elongation and opacity, overlapping their neighbours, a near-transparent population (fuzz at
silhouettes, Gaussians under the surface) and floaters, and no large Gaussian reaching past the
surface (the loss shrinks what paints over a silhouette). This module draws each of these on the
mesh surfaces a training camera sees; docs/eval/emulation.md gives each property's reason and
its measured statistic. Labels stay exact: a Gaussian on or under an entity's surface is that
entity's; a large Gaussian straddling two entities is labelled with the entity it was spawned on
and flagged as boundary noise (the 3D IoUs leave it out, as they leave out v1's; target precision
counts it as wrong); the room and the floaters are background (−1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..io.cameras.camera import Camera
from ..io.scene import SH_C0, GaussianScene, logit, quat_matrices
from ..io.shape import TIP_GAP, TIP_SIGMAS, tip_gaps
from .layout import NO_LABEL, Layout
from .options import SynthOptions
from .room import floater_centres, room_meshes
from .surface import normal_frames, raycaster, sample_points, visible_points

#: candidate surface samples per Gaussian kept (the densest detail keeps most of them)
OVERSAMPLE = 8
#: detail is measured over this many neighbours among a sparse subsample of the candidates
#: (about 1 cm on the tabletop's objects), the scale at which an edge or a texture shows
DETAIL_SAMPLE, DETAIL_K = 40_000, 12
#: normal variation (1 − resultant length of the neighbours' normals) or colour variation at
#: which a surface counts as fully detailed: about a 50° crease, a strong texture
DETAIL_FULL = 0.15
#: colour variation every untextured piece has from its colour jitter (not texture)
JITTER_COLOR_STD = 0.04 * np.sqrt(3)
#: opacity of the near-transparent Gaussians, drawn log-uniform in this range
TRANSPARENT_OPACITY = (0.005, 0.1)
#: straddling Gaussians: size per 8th-neighbour distance and opacity, uniform in these ranges
STRADDLE_SIZE, STRADDLE_OPACITY = (2.5, 6.0), (0.05, 0.5)
#: floaters: size per distance to the nearest camera (radians) and opacity, both log-uniform
FLOATER_ANGLE, FLOATER_OPACITY = (0.005, 0.03), (0.01, 0.3)
#: silhouette fit: an axis whose tip lies beyond the surface (as the overhang statistic of
#: docs/formats.md tests it) shrinks by SHRINK per round, at most FIT_ROUNDS times
SHRINK, FIT_ROUNDS = 0.75, 10


@dataclass
class Candidates:
    """Surface samples a training camera sees, with what the Gaussians kept from them inherit."""

    points: np.ndarray   # (C, 3)
    normals: np.ndarray  # (C, 3) unit
    colors: np.ndarray   # (C, 3) in [0, 1]
    entity: np.ndarray   # (C,) int32, −1 for the room

    def take(self, index: np.ndarray) -> "Candidates":
        return Candidates(self.points[index], self.normals[index], self.colors[index], self.entity[index])


def _in_image(camera: Camera, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the points project into the camera's image, in front of it."""
    x, y, z = (points @ camera.rotation.T + camera.translation).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = camera.fx * x / z + camera.cx, camera.fy * y / z + camera.cy
    return (z > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)


def _seen(caster, points: np.ndarray, normals: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(N,) bool: some camera has the point in its image with nothing in between (the room
    behind a camera is in no image, though nothing hides it from the camera's centre)."""
    seen = np.zeros(len(points), bool)
    for camera in cameras:
        rows = np.nonzero(~seen & _in_image(camera, points))[0]
        seen[rows] = visible_points(caster, points[rows], normals[rows], camera.center[None])
    return seen


def _visible_samples(meshes, colors, entities, counts, caster, cameras, rng) -> Candidates:
    """Area-uniform samples of each mesh (``counts`` each), those some camera sees."""
    parts = []
    for mesh, color, entity, count in zip(meshes, colors, entities, counts):
        points, normals, sampled = sample_points(mesh, int(count), rng, color)
        seen = _seen(caster, points, normals, cameras)
        parts.append(Candidates(points[seen], normals[seen], sampled[seen],
                                np.full(int(seen.sum()), entity, np.int32)))
    return Candidates(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("points", "normals", "colors",
                                                                                  "entity")))


def detail(candidates: Candidates, rng: np.random.Generator) -> np.ndarray:
    """(C,) surface detail in [0, 1]: normal variation (edges, creases, curvature) plus colour
    variation beyond the colour jitter (texture) among the neighbours at about 1 cm scale."""
    n = len(candidates.points)
    sample = rng.choice(n, min(n, DETAIL_SAMPLE), replace=False)
    _, near = cKDTree(candidates.points[sample]).query(candidates.points, k=min(DETAIL_K, len(sample)), workers=-1)
    near = sample[near]
    normal_variation = 1 - np.linalg.norm(candidates.normals[near].mean(axis=1), axis=1)
    color_variation = np.maximum(np.linalg.norm(candidates.colors[near].std(axis=1), axis=1) - JITTER_COLOR_STD, 0)
    return np.minimum((normal_variation + color_variation) / DETAIL_FULL, 1.0)


def thin(weight: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` indices (ascending) drawn without replacement with probability proportional to
    ``weight`` (Efraimidis–Spirakis keys): density follows the weight where the candidates suffice."""
    keys = np.log(rng.uniform(size=len(weight))) / weight
    return np.sort(np.argpartition(-keys, count - 1)[:count]) if count < len(weight) else np.arange(len(weight))


def _footprint(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(N,) 1 / squared distance to the nearest camera centre: a surface far from every camera
    covers fewer pixels per area, so training leaves it fewer Gaussians (density ∝ this)."""
    return cKDTree(centres).query(points, workers=-1)[0] ** -2.0


def _oriented(normals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z): local z along the normal, turned at random about it."""
    frame = Rotation.from_quat(normal_frames(normals)[:, [1, 2, 3, 0]])
    turn = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi, (len(normals), 1)))
    return (frame * turn).as_quat()[:, [3, 0, 1, 2]]


def _random_quats(count: int, rng: np.random.Generator) -> np.ndarray:
    quats = rng.normal(size=(count, 4))
    return quats / np.linalg.norm(quats, axis=1, keepdims=True)


def _flat_scales(size: np.ndarray, options: SynthOptions, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) scales of flat Gaussians of largest axis ``size``: the second in-plane axis up to
    a few times shorter, the normal axis exp(anisotropy ± 0.8) times shorter."""
    second = size * np.exp(-np.abs(rng.normal(0, 0.5, len(size))))
    thickness = size * np.exp(-np.maximum(rng.normal(options.anisotropy, 0.8, len(size)), 0.2))
    return np.column_stack([size, second, thickness])


def fit_to_surface(surface: np.ndarray, points: np.ndarray, quats: np.ndarray, scales: np.ndarray,
                   pixel: np.ndarray, tolerance: float) -> np.ndarray:
    """Scales of Gaussians after the silhouette fit that optimisation leaves.

    A Gaussian whose footprint reaches past the surface (over an object's silhouette, an edge, a
    thin part) paints its colour over what lies behind in the views that see that silhouette, and
    the photometric loss shrinks it across the silhouette until the overhang no longer shows: each
    in-plane axis shrinks while the point ``TIP_SIGMAS`` sigmas out along it (either way) lies
    beyond the surface (farther than ``TIP_GAP`` × that reach from every surface centre) by more
    than ``tolerance`` training pixels; an overhang of a pixel or two costs the loss next to nothing.

    Parameters
    ----------
    surface : (S, 3) the surface centres
    points : (N, 3) the centres of the Gaussians to fit
    quats : (N, 4) (w, x, y, z), local x and y in the surface plane
    scales : (N, 3) along local x, y, z
    pixel : (N,) the width of a training pixel at each centre
    tolerance : float > 0, in pixels

    Returns
    -------
    scales : (N, 3) the fitted scales; a shrunk one's normal axis stays at most its shorter in-plane one.
    """
    scales, shrunk = scales.copy(), np.zeros(len(points), bool)
    tree = cKDTree(surface)
    axes = quat_matrices(quats)
    for axis in (0, 1):
        rows = np.arange(len(points))
        for _ in range(FIT_ROUNDS):
            reach = TIP_SIGMAS * scales[rows, axis]
            gap = tip_gaps(tree, points[rows], axes[rows, :, axis], reach)
            rows = rows[(gap > TIP_GAP) & (gap * reach > tolerance * pixel[rows])]
            if not rows.size:
                break
            scales[rows, axis] *= SHRINK
            shrunk[rows] = True
    scales[shrunk, 2] = np.minimum(scales[shrunk, 2], scales[shrunk, :2].min(axis=1))
    return scales


def trained_gaussians(layout: Layout, cameras: Sequence[Camera], options: SynthOptions, rng: np.random.Generator
                      ) -> Tuple[GaussianScene, np.ndarray, np.ndarray]:
    """(scene, entity per Gaussian (−1 background), boundary-noise flag) of emulation v2."""
    room = room_meshes()
    caster = raycaster([piece.mesh for piece in layout.pieces] + [mesh for mesh, _ in room])
    # every (n/16)-th training view, about 16 spread over them: visibility ray casts every candidate
    # from each camera, a cost per camera; density and the fit's pixel measure from the same ones
    probes = cameras[:: max(1, len(cameras) // 16)]
    centres = np.array([c.center for c in probes])
    total = options.n_gaussians
    n_room, n_float = int(round(total * options.room_fraction)), int(round(total * options.floater_fraction))
    n_straddle = int(round(total * options.noise_fraction))
    n_transparent = int(round(total * options.transparent_fraction))
    n_surface = total - n_room - n_float - n_straddle - n_transparent

    areas = np.array([piece.mesh.area for piece in layout.pieces])
    counts = np.maximum(200, np.round(OVERSAMPLE * n_surface * areas / areas.sum()))
    pieces = layout.pieces
    objects = _visible_samples([p.mesh for p in pieces], [None if p.textured else p.color for p in pieces],
                               [p.entity for p in pieces], counts, caster, probes, rng)
    object_detail = detail(objects, rng)
    kept = thin(options.detail_contrast ** object_detail * _footprint(objects.points, centres), n_surface, rng)
    objects, object_detail = objects.take(kept), object_detail[kept]
    room_areas = np.array([mesh.area for mesh, _ in room])
    walls = _visible_samples([m for m, _ in room], [c for _, c in room], [NO_LABEL] * len(room),
                             np.round(OVERSAMPLE * n_room * room_areas / room_areas.sum()), caster, probes, rng)
    walls = walls.take(thin(_footprint(walls.points, centres), n_room, rng))
    surface = Candidates(*(np.concatenate([getattr(objects, f), getattr(walls, f)])
                           for f in ("points", "normals", "colors", "entity")))

    # Sizes follow the local spacing (the 8th-neighbour distance): small where detail made the
    # Gaussians dense, large on flat uniform surfaces and the room.
    distance, near = cKDTree(surface.points).query(surface.points, k=8, workers=-1)
    spacing = distance[:, 7]
    size = options.overlap * spacing * np.exp(rng.normal(0, options.size_jitter, len(spacing)))
    scales = [_flat_scales(size, options, rng)]
    means, normals, colors = [surface.points], [surface.normals], [surface.colors]
    opacity = [rng.uniform(0.1, 1.0, len(spacing))]
    entity, noise = [surface.entity], [np.zeros(len(spacing), bool)]

    # Near-transparent Gaussians: half under the surface, half fuzz just outside it on detail
    # (silhouettes, edges), both the surface's entity.
    under = rng.integers(len(objects.points), size=n_transparent // 2)
    fuzz_weight = object_detail + 0.05
    fuzz = rng.choice(len(objects.points), n_transparent - len(under), p=fuzz_weight / fuzz_weight.sum())
    for rows, side in ((under, -1.0), (fuzz, 1.0)):
        offset = side * spacing[rows] * rng.uniform(0.3, 1.5, len(rows))
        means.append(surface.points[rows] + offset[:, None] * surface.normals[rows])
        normals.append(surface.normals[rows])
        colors.append(surface.colors[rows])
        scales.append(_flat_scales(size[rows] * rng.uniform(1.0, 2.0, len(rows)), options, rng))
        opacity.append(np.exp(rng.uniform(*np.log(TRANSPARENT_OPACITY), len(rows))))
        entity.append(surface.entity[rows])
        noise.append(np.zeros(len(rows), bool))

    # Large Gaussians straddling two entities (contacts, an object against the table): midway
    # between a surface Gaussian and its nearest neighbour of another entity.
    other = surface.entity[near] != surface.entity[:, None]
    boundary = np.nonzero(other.any(axis=1) & (surface.entity >= 0))[0]
    if n_straddle and len(boundary):
        rows = boundary[rng.integers(len(boundary), size=n_straddle)]
        partner = near[rows, np.argmax(other[rows], axis=1)]
        means.append((surface.points[rows] + surface.points[partner]) / 2)
        normals.append(surface.normals[rows])
        colors.append((surface.colors[rows] + surface.colors[partner]) / 2)
        scales.append(_flat_scales(spacing[rows] * rng.uniform(*STRADDLE_SIZE, len(rows)), options, rng))
        opacity.append(rng.uniform(*STRADDLE_OPACITY, len(rows)))
        entity.append(surface.entity[rows])
        noise.append(np.ones(len(rows), bool))

    # Floaters explain a few pixels of some training views: a size that subtends a small angle
    # from the nearest camera, the colour of some surface behind them, mostly faint.
    floaters = floater_centres(cameras, n_float, rng)
    depth = cKDTree([c.center for c in cameras]).query(floaters, workers=-1)[0] if n_float else np.zeros(0)
    means.append(floaters)
    normals.append(_random_quats(n_float, rng)[:, 1:])
    colors.append(surface.colors[rng.integers(len(surface.colors), size=n_float)])
    scales.append(_flat_scales(depth * np.exp(rng.uniform(*np.log(FLOATER_ANGLE), n_float)), options, rng))
    opacity.append(np.exp(rng.uniform(*np.log(FLOATER_OPACITY), n_float)))
    entity.append(np.full(n_float, NO_LABEL, np.int32))
    noise.append(np.zeros(n_float, bool))

    opacity_all = np.clip(np.concatenate(opacity), 1e-4, 0.999)
    quats = _oriented(np.concatenate(normals), rng)
    if options.silhouette_fit:
        # the surface and the straddling Gaussians; the faint ones show no overhang, floaters no surface
        fitted = np.concatenate(noise)
        fitted[:len(spacing)] = True
        all_scales, all_means = np.concatenate(scales), np.concatenate(means)
        pixel = cKDTree(centres).query(all_means[fitted], workers=-1)[0] / np.mean([c.fx for c in cameras])
        all_scales[fitted] = fit_to_surface(surface.points, all_means[fitted], quats[fitted], all_scales[fitted], pixel,
                                            options.silhouette_fit)
        scales = [all_scales]
    scene = GaussianScene(means=np.concatenate(means), quats=quats,
                          log_scales=np.log(np.concatenate(scales)), opacity_logits=logit(opacity_all),
                          sh=((np.concatenate(colors) - 0.5) / SH_C0)[:, None, :])
    return scene, np.concatenate(entity), np.concatenate(noise)
