"""What ``pairgs inspect`` reports about a splat file (any format), a camera file, a COLMAP model or
a scene folder."""

from __future__ import annotations

import os
from collections import Counter
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..errors import PairGSError, PathLike
from .cameras.camera import Camera
from .cameras.colmap import is_colmap_model, read_colmap_intrinsics
from .cameras.reader import camera_format, read_cameras
from .discovery import discover
from .features import LEVEL_NAMES, read_language_features
from .formats import registry
from .gaussians import read_gaussians
from .scene import GaussianScene
from .shape import shape_statistics


def _stats(values: np.ndarray) -> Optional[Dict[str, float]]:
    """min/median/mean/max; None for no values (a splat file of 0 Gaussians)."""
    values = np.asarray(values, dtype=np.float64)
    if not values.size:
        return None
    return {"min": float(values.min()), "median": float(np.median(values)),
            "mean": float(values.mean()), "max": float(values.max())}


def summarize_scene(scene: GaussianScene) -> Dict:
    low, high = scene.bounds()
    return {"gaussians": len(scene), "sh_degree": scene.sh_degree,
            "has_normals": scene.normals is not None,
            "bbox_min": low.tolist(), "bbox_max": high.tolist(),
            "opacity": _stats(scene.opacities), "max_scale": _stats(scene.scales.max(axis=1))}


def summarize_gaussians(path: str, kind: str, stats: bool = False) -> Dict:
    """Summary of a splat file or SOG folder of format ``kind``: that, then :func:`summarize_scene`
    (and the shape statistics under ``"shape"`` when ``stats``)."""
    scene = read_gaussians(path, kind)
    summary = {"kind": "gaussians", "path": path, "format": kind, "format_name": registry.splat_format(kind).label,
               **summarize_scene(scene)}
    if stats:
        summary["shape"] = shape_statistics(scene)
    return summary


def summarize_cameras(cameras: Sequence[Camera]) -> Dict:
    sizes = Counter(f"{c.width}x{c.height}" for c in cameras)
    centers = np.array([c.center for c in cameras])
    return {"cameras": len(cameras), "resolutions": dict(sizes),
            "models": dict(Counter(c.model for c in cameras)),
            "fx": _stats([c.fx for c in cameras]), "fy": _stats([c.fy for c in cameras]),
            "distorted": sum(1 for c in cameras if any(abs(d) > 0 for d in c.distortion)),
            "center_min": centers.min(axis=0).tolist(), "center_max": centers.max(axis=0).tolist()}


def summarize_intrinsics(path: str) -> Dict:
    intrinsics = read_colmap_intrinsics(path)
    entries = [{"camera_id": c.camera_id, "model": c.model, "width": c.width, "height": c.height,
                "params": list(c.params)} for c in intrinsics.values()]
    return {"cameras": len(entries), "models": dict(Counter(e["model"] for e in entries)),
            "intrinsics": entries}


def summarize_features(folder: str, cameras: Sequence[Camera] = ()) -> Dict:
    features = read_language_features(folder)
    masks: List[List[int]] = [[] for _ in LEVEL_NAMES]
    for view in features.views:
        for level in range(len(LEVEL_NAMES)):
            masks[level].append(view.level(level).n_masks)
    summary = {"feature_views": len(features.views), "feature_dim": features.dim,
               "encoder": features.encoder,
               "mask_resolutions": dict(Counter(f"{v.shape[1]}x{v.shape[0]}" for v in features.views)),
               "masks_per_view": {name: _stats(masks[i]) for i, name in enumerate(LEVEL_NAMES)}}
    if cameras:
        matched = features.match(cameras)
        summary["unmatched_views"] = matched.unmatched_views
        summary["unmatched_cameras"] = matched.unmatched_cameras
    return summary


def summarize_path(path: PathLike, stats: bool = False) -> Dict:
    """A JSON-ready summary of whatever ``path`` is; PairGSError for unreadable input. ``stats``
    adds the shape statistics of its Gaussians (:func:`~pairgs_ros.io.shape.shape_statistics`,
    with the cameras of a scene folder) under ``"shape"``."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise PairGSError("no such file or folder", path)
    name = os.path.basename(path)
    if os.path.isfile(path) and name.endswith(("cameras.bin", "cameras.txt")):
        return {"kind": "colmap cameras", "path": path, **summarize_intrinsics(path)}
    # a folder or a .json may be a splat (a SOG) or not; any other file is one. Each is sniffed
    # once and its format passed on to the reader.
    splat = registry.find_format(path) if os.path.isdir(path) or name.endswith(".json") \
        else registry.detect_format(path)
    if splat is not None:
        return summarize_gaussians(path, splat, stats)
    if os.path.isfile(path):
        kind = camera_format(path)
        return {"kind": kind, "path": path, **summarize_cameras(read_cameras(path, kind))}
    if is_colmap_model(path) and not os.path.isdir(os.path.join(path, "point_cloud")):
        return {"kind": "colmap model", "path": path, **summarize_cameras(read_cameras(path, "colmap"))}
    files = discover(path)
    if files.gaussians is None and files.cameras is None and files.features is None:
        raise PairGSError("no splat file, cameras.json, sparse/, transforms.json or language_features/ "
                          "found", path)
    summary: Dict = {"kind": "scene", "path": path, "files": files.paths}
    scene: Optional[GaussianScene] = None
    if files.gaussians:
        summary["format"] = files.gaussians_format or registry.detect_format(files.gaussians)
        scene = read_gaussians(files.gaussians, summary["format"])
        summary.update(summarize_scene(scene))
    cameras: List[Camera] = []
    if files.cameras:
        cameras = read_cameras(files.cameras, files.cameras_format)
        summary.update(summarize_cameras(cameras))
    if files.features:
        summary.update(summarize_features(files.features, cameras))
    if stats and scene is not None:
        summary["shape"] = shape_statistics(scene, cameras)
    return summary


def format_summary(summary: Dict) -> str:
    """Human-readable lines for a summary dict."""
    lines = [f"{summary['kind']}: {summary['path']}"]
    for key, value in summary.items():
        if key in ("kind", "path"):
            continue
        if isinstance(value, dict) and value and any(isinstance(v, dict) for v in value.values()):
            lines.append(f"  {key}:")
            lines += [f"    {k}: {_fmt(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            lines.append(f"  {key}:")
            lines += [f"    {_fmt(v)}" for v in value]
        else:
            lines.append(f"  {key}: {_fmt(value)}")
    return "\n".join(lines)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        if len(value) > 8:
            return f"[{', '.join(_fmt(v) for v in value[:8])}, … {len(value)} in all]"
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)
