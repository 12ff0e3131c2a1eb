"""Timing workloads on real Gaussians: any readable splat file, tiled on a grid to the size asked
for, seen by a ring of cameras around it, with mask maps from a cheap segmentation of its own
renders.

The masks make a *timing* workload, not a quality one: stage IN composites every Gaussian of a
real capture (its footprints, opacities and depth complexity) whatever the masks say, and the
later stages see mask maps and feature tables of the usual shapes. Nothing here measures how
well a build segments.
"""

from __future__ import annotations

import math
import os
import time
from typing import Dict, List, Optional

import numpy as np

#: elevations (degrees) of the camera rings around a tiled scene
ELEVATIONS = (15.0, 35.0, 55.0)
#: masks are segmented at 1/MASK_SUBSAMPLE of the mask resolution and enlarged (nearest pixel)
MASK_SUBSAMPLE = 8
#: colour levels per channel of the segmentation; segments smaller than MIN_SEGMENT px (at the
#: segmentation's resolution) are left without a mask
COLOR_LEVELS, MIN_SEGMENT = 4, 4
#: feature dimension of the mask table (OpenCLIP ViT-B-16's)
FEATURE_DIM = 512


def _robust_box(means: np.ndarray):
    """(low, high) corners of the 1st–99th percentiles of the centres: floaters far from a
    capture do not set its tile spacing or the cameras' distance."""
    return np.percentile(means, 1, axis=0), np.percentile(means, 99, axis=0)


def tile(scene, size: Optional[int]):
    """``scene`` copied on a near-square grid in its x–y plane until it holds ``size`` Gaussians
    (the last copy cut short); the scene itself when ``size`` is None or not larger.

    Returns
    -------
    tiled : GaussianScene of ``size`` Gaussians
    copies : int, the number of (partial) copies
    """
    from ..io.scene import GaussianScene

    n = len(scene)
    if size is None or size <= n:
        return (scene if size is None or size == n else scene.subset(np.arange(size))), 1
    copies = math.ceil(size / n)
    columns = math.ceil(math.sqrt(copies))
    low, high = _robust_box(scene.means)
    step = 1.1 * (high - low)
    offsets = np.array([[(c % columns) * step[0], (c // columns) * step[1], 0.0] for c in range(copies)], np.float32)
    index = np.arange(size) % n
    which = np.arange(size) // n
    tiled = GaussianScene(means=scene.means[index] + offsets[which], quats=scene.quats[index],
                          log_scales=scene.log_scales[index], opacity_logits=scene.opacity_logits[index],
                          sh=scene.sh[index], normals=None)
    return tiled, copies


def ring_cameras(scene, views: int, width: int, height: int, fov_x_deg: float = 60.0) -> List:
    """``views`` cameras on rings around the scene's robust box (z up), far enough that the box
    fills most of the narrower field of view."""
    from ..io.cameras.rigs import orbit_cameras

    low, high = _robust_box(scene.means)
    half_diagonal = 0.5 * float(np.linalg.norm(high - low))
    fov_y = 2 * math.atan(math.tan(math.radians(fov_x_deg) / 2) * height / width)
    radius = 1.05 * half_diagonal / math.sin(min(math.radians(fov_x_deg), fov_y) / 2)
    return orbit_cameras(target=0.5 * (low + high), radius=radius, elevations_deg=ELEVATIONS, count=views,
                         width=width, height=height, fov_x_deg=fov_x_deg)


def segment(rgb: np.ndarray, alpha: np.ndarray):
    """A render's segments: connected pixels of one quantised colour (covered pixels only).

    Returns
    -------
    ids : (H, W) int32, local segment id, −1 where none
    colours : (M,) int64, the quantised colour (0..COLOR_LEVELS³−1) of each segment
    """
    from scipy import ndimage

    levels = np.minimum((rgb * COLOR_LEVELS).astype(np.int64), COLOR_LEVELS - 1)
    code = (levels[..., 0] * COLOR_LEVELS + levels[..., 1]) * COLOR_LEVELS + levels[..., 2]
    code[alpha < 0.5] = -1
    ids = np.full(code.shape, -1, np.int32)
    colours = []
    for value in np.unique(code[code >= 0]):
        labels, count = ndimage.label(code == value)
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        keep = np.nonzero(sizes[1:] >= MIN_SEGMENT)[0] + 1
        renumber = np.full(count + 1, -1, np.int32)
        renumber[keep] = len(colours) + np.arange(len(keep), dtype=np.int32)
        ids[labels > 0] = renumber[labels[labels > 0]]
        colours += [value] * len(keep)
    return ids, np.asarray(colours, np.int64)


def write_timing_scene(folder: str, source: str, size: Optional[int], views: int, width: int, height: int,
                       device: str = "cpu") -> Dict:
    """Write a scene folder (``point_cloud.ply``, ``cameras.json``, ``language_features/``) of
    ``source`` tiled to ``size`` Gaussians; returns what describes it (for the benchmark's JSON).

    Each view's masks are segments of its render at 1/:data:`MASK_SUBSAMPLE` resolution,
    enlarged to ``width`` × ``height``; the same map stands at all four SAM levels. A segment's
    feature is one fixed random unit vector per quantised colour, so segments of one colour
    agree across views.
    """
    from ..io.cameras.cameras_json import write_cameras_json
    from ..io.features import write_meta, write_view
    from ..io.gaussians import read_gaussians
    from ..io.scene import write_ply
    from ..io.shape import shape_statistics
    from ..io.summary import summarize_scene
    from ..raster import prepare, render

    started = time.perf_counter()
    original = read_gaussians(source)
    scene, copies = tile(original, size)
    cameras = ring_cameras(scene, views, width, height)
    features_dir = os.path.join(folder, "language_features")
    os.makedirs(features_dir, exist_ok=True)
    write_ply(scene, os.path.join(folder, "point_cloud.ply"), normals=False)
    write_cameras_json(cameras, os.path.join(folder, "cameras.json"))
    rng = np.random.default_rng(0)
    table = rng.normal(size=(COLOR_LEVELS ** 3, FEATURE_DIM)).astype(np.float32)
    table /= np.linalg.norm(table, axis=1, keepdims=True)
    prepared = prepare(scene, device)
    small_w, small_h = max(1, width // MASK_SUBSAMPLE), max(1, height // MASK_SUBSAMPLE)
    masks = []
    for camera in cameras:
        rgb, alpha = render(prepared, camera.scaled(small_w, small_h))
        ids, colours = segment(rgb, alpha)
        full = np.repeat(np.repeat(ids, MASK_SUBSAMPLE, axis=0), MASK_SUBSAMPLE, axis=1)
        full = np.pad(full, ((0, max(0, height - full.shape[0])), (0, max(0, width - full.shape[1]))), mode="edge")
        write_view(features_dir, camera.name, np.broadcast_to(full[:height, :width], (4, height, width)), table[colours])
        masks.append(len(colours))
    write_meta(features_dir, "random:timing-workload", FEATURE_DIM,
               made_by="python -m pairgs_ros.bench (colour segments of the scene's own renders)")
    # The source's shape statistics as `pairgs inspect --stats` reports them: what makes its
    # Gaussians costlier to composite than generated ones (sizes, overlap, opacity).
    source_shape = {**summarize_scene(original), "shape": shape_statistics(original)}
    return {"source": os.path.abspath(source), "source_shape": source_shape, "copies": copies,
            "size": len(scene), "views": views, "width": width, "height": height,
            "masks_per_view": float(np.mean(masks)), "prepare_s": time.perf_counter() - started}


def step_ms(prepared, cameras) -> Dict[str, float]:
    """Milliseconds per view of each step of the CPU rasterizer (projection, depth sort, gather and
    binning, splatting, reduce), over ``cameras`` after the first as :func:`.cases.time_views`."""
    from ..raster import numba_backend
    from ..raster.conventions import project_cpu

    timings: Dict[str, float] = {}
    for camera in cameras[1:]:
        started = time.perf_counter()
        projected = project_cpu(prepared, camera)
        timings["project"] = timings.get("project", 0.0) + time.perf_counter() - started
        numba_backend.rasterize(projected, camera.width, camera.height, timings=timings)
    return {step: 1e3 * seconds / (len(cameras) - 1) for step, seconds in timings.items()}


def case_raster_gaussians(source: str, size: Optional[int], width: int, height: int, views: int = 12) -> Dict:
    """The rasterizer alone on ``source`` tiled to ``size``, over ``views`` cameras of the ring
    (:func:`.cases.time_views`), and where its time goes (:func:`step_ms`, a second pass)."""
    from ..io.gaussians import read_gaussians
    from ..raster import prepare
    from .cases import time_views

    scene, copies = tile(read_gaussians(source), size)
    prepared, cameras = prepare(scene, "cpu"), ring_cameras(scene, views, width, height)
    return {"source": os.path.abspath(source), "gaussians": len(scene), "copies": copies,
            **time_views(prepared, cameras), "step_ms_per_view": step_ms(prepared, cameras)}
