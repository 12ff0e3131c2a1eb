"""The PairGS pipeline: IN → SP → PA → HC → SR, with per-stage timings, progress and the cache.

``build(scene, params)`` returns a :class:`~pairgs_ros.cache.SegmentationModel` (the cluster tree
and one feature per node), loading it from the model cache when it is there and current;
:class:`~pairgs_ros.query.QueryEngine` answers text queries on it. The stages are
``docs/method.md``'s; each lives in its own module (raster, graph, tree, refine).

The stage modules (torch, numba kernels) are imported when a build runs, not when a cached model
is loaded: a node restarting from its cache imports neither torch nor numba
(``tests/test_imports.py`` holds it to that). A cache hit reads no input file that is unchanged
since the model kept its content hash (see :mod:`.cache`).
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

import numpy as np

from .cache import (
    SegmentationModel,
    cache_key,
    cache_path,
    check_cache_dir,
    default_cache_dir,
    file_hashes,
    input_files,
    scene_models,
)
from .errors import PairGSError, PathLike, check_cancel
from .io.cameras.reader import read_cameras
from .io.discovery import SceneFiles, discover
from .io.features import FeatureLevel, check_levels, read_language_features
from .io.gaussians import read_gaussians
from .io.scene import GaussianScene
from .params import STAGES, PairGSParams

__all__ = ["STAGES", "SceneInputs", "Lifted", "build", "check_files", "format_timings", "lift", "load_cached",
           "load_inputs", "remembered_params", "run_pipeline"]

# --------------------------------------------------------------------------- inputs


@dataclass
class SceneInputs:
    """Everything stage IN needs, loaded once: the scene, and per view its camera (at the mask
    resolution), its mask-id map and its full-dimension mask features."""

    files: SceneFiles
    scene: GaussianScene
    cameras: list
    levels: List[FeatureLevel]
    encoder: Optional[str]
    dim: int
    part_masks: Optional[List[np.ndarray]] = None  # per view the mask ids of the part level, if loaded


def check_files(files: SceneFiles) -> None:
    """PairGSError naming the first input a build needs and the scene lacks."""
    preprocess = ("'pairgs preprocess SCENE --sam-checkpoint sam_vit_h_4b8939.pth --clip-checkpoint "
                  "open_clip_pytorch_model.bin'")
    what = {"gaussians": "point_cloud/iteration_*/point_cloud.ply or other splat file",
            "cameras": f"cameras.json, sparse/0 or transforms.json (for a splat file alone, {preprocess} with "
                       "--render-views N makes cameras and features; see docs/preprocess.md)",
            "features": f"language_features/ folder: make it with {preprocess} (add --render-views N for a splat "
                        "file alone; see docs/preprocess.md)"}
    for name, description in what.items():
        if getattr(files, name) is None:
            raise PairGSError(f"scene has no {description}", files.root or "the given paths")


def load_inputs(files: SceneFiles, feature_level: int = 0, gaussians: Optional[GaussianScene] = None,
                part_level: Optional[int] = None) -> SceneInputs:
    """Read a scene's Gaussians (unless given), cameras and features at ``feature_level``, and the
    mask maps of ``part_level`` when given (PairGS with part evidence)."""
    check_files(files)
    return _read_inputs(files, feature_level, gaussians, part_level)


def _read_inputs(files: SceneFiles, feature_level: int, gaussians: Optional[GaussianScene],
                 part_level: Optional[int]) -> SceneInputs:
    """:func:`load_inputs` on files :func:`check_files` passed."""
    scene = gaussians if gaussians is not None else read_gaussians(files.gaussians, files.gaussians_format)
    if len(scene) == 0:
        raise PairGSError("holds 0 Gaussians: nothing to segment", files.gaussians)
    features = read_language_features(files.features)
    matched = features.match(read_cameras(files.cameras, files.cameras_format))
    if not matched.views:
        raise PairGSError("no feature view matches a camera (by image name)", files.features)
    levels = [view.level(feature_level) for view in matched.views]
    check_levels(matched.views, levels, feature_level)
    parts = None if part_level is None else [view.level(part_level).mask_ids for view in matched.views]
    return SceneInputs(files=files, scene=scene, cameras=matched.cameras, levels=levels,
                       encoder=features.encoder, dim=features.dim, part_masks=parts)


# --------------------------------------------------------------------------- stages


class StageTimer:
    """Collects per-stage wall time; calls ``on_stage(stage)`` as each stage starts and stops
    with BuildCancelled before a stage when ``cancel`` is set."""

    def __init__(self, on_stage: Optional[Callable[[str], None]] = None, cancel: Optional[threading.Event] = None):
        self.timings: Dict[str, float] = {}
        self.on_stage = on_stage
        self.cancel = cancel

    def run(self, stage: str, function, *args, **kwargs):
        check_cancel(self.cancel)
        if self.on_stage is not None:
            self.on_stage(stage)
        started = time.perf_counter()
        result = function(*args, **kwargs)
        self.timings[stage] = time.perf_counter() - started
        return result


def lift_reduced(inputs: SceneInputs, dim: int, variant: str, device="cpu", near: float = 0.01,
                 progress: bool = True, keep_id_maps: bool = True, cancel: Optional[threading.Event] = None,
                 use_parts: bool = False):
    """Stage IN with the mask features reduced to ``dim`` by PCA: (MultiViewStats, PCA).

    The PCA is fitted on all views' masks weighted by their pixel area and applied before
    lifting: lifting is a weighted mean, so lifting the reduced features equals reducing the
    lifted ones, and no (N, 512) array is ever formed. ``use_parts`` also reconciles the part
    level's masks (``inputs.part_masks``) into ``m_iv_part``.
    """
    if use_parts and inputs.part_masks is None:
        raise PairGSError("part evidence needs the part level's masks: load the inputs with part_level")
    tables = np.concatenate([lv.features for lv in inputs.levels])
    areas = np.concatenate([np.bincount(lv.mask_ids[lv.mask_ids >= 0].ravel(), minlength=lv.n_masks)
                            for lv in inputs.levels]).astype(np.float64)
    if len(tables) == 0 or areas.sum() <= 0:
        raise PairGSError("no masks in any view at the chosen feature level", inputs.files.features)
    from .graph import fit_pca
    from .raster import ViewInput, gather_views, prepare

    pca = fit_pca(tables, dim=dim, weights=areas)
    parts = inputs.part_masks if use_parts else None
    views = [ViewInput(camera, lv.mask_ids, pca.transform(lv.features) if lv.n_masks else
                       np.zeros((0, dim), np.float32), None if parts is None else parts[v])
             for v, (camera, lv) in enumerate(zip(inputs.cameras, inputs.levels))]
    stats = gather_views(prepare(inputs.scene, device), views, lift=variant, near=near, progress=progress,
                         keep_id_maps=keep_id_maps, cancel=cancel, part_masks=use_parts)
    return stats, pca


def _stage_in(inputs: SceneInputs, params: PairGSParams, device, progress: bool, cancel=None):
    return lift_reduced(inputs, params.pca_dim, params.variant, device, params.near, progress, cancel=cancel,
                        use_parts=params.part_levels > 0)


def _relation_codes(stats, params: PairGSParams) -> np.ndarray:
    """The (N, V) mask codes m_iv that relate Gaussians (stage PA), by ``index_mode``."""
    from .graph import centre_only_codes, relation_codes

    if params.index_mode == "max":
        return relation_codes(stats.m_iv, stats.m_center, stats.m_max)
    return centre_only_codes(stats.m_iv, stats.m_center)


def _stage_sp(inputs: SceneInputs, stats, params: PairGSParams, device):
    """(node descriptors, kNN edges, the (N, V) mask codes that relate Gaussians, which PA reuses)."""
    from .graph import knn_edges, node_descriptors, related

    codes = _relation_codes(stats, params)
    nodes = related(codes)
    if len(nodes) <= params.k:
        cause = _outside_cameras(inputs) or "do the masks cover the scene?"
        raise PairGSError(f"only {len(nodes)} of {len(stats.m_iv)} Gaussians fall inside a mask in some view; "
                          f"relating them needs more than k = {params.k}: {cause}")
    descriptors = node_descriptors(stats.lifted[nodes], inputs.scene.means[nodes], k=params.k,
                                   sample_size=params.lambda_sample, seed=params.seed,
                                   scale=None if params.scale_position else 1.0)
    return descriptors, knn_edges(descriptors.z, k=params.k, mode=params.edge_mode, device=device, ids=nodes), codes


def _stage_pa(stats, edges, codes: np.ndarray, params: PairGSParams, device):
    from .graph import affinity
    from .raster.conventions import INVISIBLE

    weight = stats.weight if params.use_contribution else (stats.m_iv != INVISIBLE).astype(np.float32)
    part = affinity(edges, stats.m_iv_part, weight, device=device) if params.part_levels else None
    return affinity(edges, codes, weight, device=device), part


def _stage_hc(edges, weights, part_weights, n, params: PairGSParams):
    from .tree import hdbscan_tree, single_level_dbscan, tree_dbscan

    if params.clustering == "dbscan":
        return single_level_dbscan(edges.src, edges.dst, weights, n, k=params.k, theta=params.theta_min)
    if params.clustering == "hdbscan":
        return hdbscan_tree(edges.src, edges.dst, weights, n, min_samples=params.k)
    return tree_dbscan(edges.src, edges.dst, weights, n, k=params.k, thresholds=params.thresholds,
                       rho_min=params.rho_min, part_weight=part_weights, part_levels=params.part_levels)


@dataclass(frozen=True)
class Lifted:
    """Stage IN's output, reusable by runs that differ only in later stages (ablations)."""

    stats: object
    pca: object
    seconds: float


def lift(inputs: SceneInputs, params: PairGSParams, device="auto", progress: bool = True) -> Lifted:
    """Stage IN alone."""
    started = time.perf_counter()
    from .device import resolve_device

    stats, pca = _stage_in(inputs, params, resolve_device(device), progress)
    return Lifted(stats, pca, time.perf_counter() - started)


def run_pipeline(inputs: SceneInputs, params: PairGSParams, device="auto", progress: bool = True,
                 on_stage: Optional[Callable[[str], None]] = None, lifted: Optional[Lifted] = None,
                 cancel: Optional[threading.Event] = None) -> SegmentationModel:
    """All stages on loaded inputs (no cache). ``lifted`` reuses a stage IN run with the same
    variant and feature level; its time is reported as IN. Setting ``cancel`` stops the run
    with BuildCancelled at the next view, level or stage."""
    from .completion import completion_graph
    from .device import resolve_device
    from .raster.multiview import sample_at
    from .refine import refine

    device = resolve_device(device)
    timer = StageTimer(on_stage, cancel)
    if lifted is None:
        stats, pca = timer.run("IN", _stage_in, inputs, params, device, progress, cancel)
    else:
        stats, pca = lifted.stats, lifted.pca
        timer.timings["IN"] = lifted.seconds
    descriptors, edges, codes = timer.run("SP", _stage_sp, inputs, stats, params, device)
    weights, part_weights = timer.run("PA", _stage_pa, stats, edges, codes, params, device)
    tree = timer.run("HC", _stage_hc, edges, weights, part_weights, len(inputs.scene), params)
    # PairGS-Fast's ID maps are coarser than the masks: SR compares the masks sampled at them.
    masks = [sample_at(lv.mask_ids, *ids.shape) for lv, ids in zip(inputs.levels, stats.id_maps)]
    refined = timer.run("SR", refine, tree, stats.m_iv, stats.weight, stats.id_maps,
                        masks, lambda v: inputs.levels[v].features,
                        inputs.scene.opacities, tau=params.tau_iou,
                        view_check=params.view_check, progress=progress, cancel=cancel)
    info = {"gaussians": len(inputs.scene), "views": len(inputs.cameras), "edges": int(len(edges.src)),
            "lambda": descriptors.scale, "nodes": len(tree), "device": str(device),
            "evaluations": int(stats.evaluations), "pca_explained": float(pca.explained.sum()),
            "mean_affinity": float(weights.mean()) if len(weights) else 0.0}
    seen = stats.weight.sum(axis=1, dtype=np.float64)
    centres = np.stack([camera.center for camera in inputs.cameras]).astype(np.float32)
    view_centres = (stats.weight @ centres) / np.maximum(seen, 1e-30)[:, None]
    started = time.perf_counter()
    completion = completion_graph(tree, refined.valid, edges.src, edges.dst, weights, stats.lifted,
                                  inputs.scene.means, inputs.scene.quats, inputs.scene.log_scales)
    # made after the paper's five stages, so timed apart from them
    info["completion_s"] = time.perf_counter() - started
    return SegmentationModel(tree=tree, node_features=refined.features, node_valid=refined.valid,
                             encoder=inputs.encoder, params=params, gaussian_weight=seen.astype(np.float32),
                             view_centres=view_centres.astype(np.float32), timings=timer.timings, info=info,
                             completion=completion)


def check_usable(model: SegmentationModel, where: str, inputs: Optional[SceneInputs] = None) -> None:
    """PairGSError, saying why, when no node of ``model`` could answer a query: the tree is
    empty, or no node has a feature. (Ablations in ``pairgs eval`` may yield such models; a
    build must not, since every query would then answer nothing.) With the ``inputs`` it was
    built from, most Gaussians lying outside every camera is named as the cause."""
    info, tree = model.info, model.tree
    seen = int((model.gaussian_weight > 0).sum())
    if len(tree) and model.node_valid.any():
        return
    outside = _outside_cameras(inputs)
    if len(tree) == 0:
        why = outside or ("most are hidden behind very large Gaussians (scales stored linear instead of log?)"
                          if seen < tree.n_points / 2 else "the masks do not agree between neighbouring Gaussians "
                          "(masks of other images?)")
        raise PairGSError(
            f"the build yields no tree node: no Gaussian is core at the lowest threshold {model.params.theta_min:g} "
            f"(mean affinity {info['mean_affinity']:.2f}; {seen} of {tree.n_points} Gaussians seen by a view): "
            f"{why}", where)
    raise PairGSError(
        f"the build yields no node with a feature: none of the {len(tree)} tree nodes passes the view check "
        f"(view_check={model.params.view_check}, mask IoU >= tau_iou={model.params.tau_iou:g}) with a non-zero mask "
        "feature: "
        f"{outside or 'the masks are too weak for it (try --param tau_iou=0.1) or of other images'}", where)


def _outside_cameras(inputs: Optional[SceneInputs]) -> Optional[str]:
    """The cause, when at least half the Gaussians lie outside every camera's view."""
    from .io.shape import unseen

    if inputs is None:
        return None
    outside, total = unseen(inputs.scene.means, inputs.cameras), len(inputs.scene)
    if outside < total / 2:
        return None
    return (f"{outside} of {total} Gaussians lie outside every camera's view (are the cameras this splat "
            "file's, in its frame?)")


def build(scene: Optional[PathLike], params: Optional[PairGSParams] = None, device="auto",
          cache_dir: Optional[str] = None, use_cache: bool = True, progress: bool = True,
          files: Optional[SceneFiles] = None, on_stage: Optional[Callable[[str], None]] = None,
          gaussians: Optional[GaussianScene] = None, cancel: Optional[threading.Event] = None,
          refresh: bool = False) -> SegmentationModel:
    """Build (or load from cache) the model of the scene folder ``scene``.

    ``files`` overrides discovery (explicit PLY / cameras / features paths); ``gaussians`` is the
    scene's PLY when the caller has read it already (it is then not read again); ``on_stage(name)``
    is called as each stage starts (``cache`` while the cached model is looked up, ``load`` while
    the inputs are read); setting ``cancel`` stops the build (BuildCancelled) and writes no model;
    ``refresh`` builds anew even when a current model is cached, and replaces it.
    """
    params = params or PairGSParams()
    files = files or discover(scene)
    check_files(files)
    cache_dir = cache_dir or default_cache_dir(files)
    if use_cache:
        check_cache_dir(cache_dir)  # before the build, not after it
    if on_stage is not None:
        on_stage("cache")
    path = cache_path(cache_dir, files, params)
    if use_cache and os.path.isdir(path):
        raise PairGSError("a folder is where the model file belongs; remove it or use another cache folder", path)
    cached = None
    if use_cache and not refresh and os.path.exists(path):
        try:
            cached = SegmentationModel.load(path)
        except PairGSError as exc:
            warnings.warn(f"{path}: unreadable model cache, rebuilding it: {exc.message}", stacklevel=2)
    hashes = file_hashes(input_files(files), cached.input_hashes if cached is not None else None)
    key = cache_key(params, hashes)
    if cached is not None:
        if cached.key == key:
            cached.info["cache"] = path
            return cached
        warnings.warn(f"{path}: stale cache (inputs, parameters or algorithm changed); rebuilding", stacklevel=2)
    if on_stage is not None:
        on_stage("load")
    inputs = _read_inputs(files, params.feature_level, gaussians,
                          params.part_feature_level if params.part_levels else None)
    model = run_pipeline(inputs, params, device=device, progress=progress, on_stage=on_stage, cancel=cancel)
    check_usable(model, files.root or files.gaussians, inputs)
    model.key, model.input_hashes = key, hashes
    if use_cache:
        model.save(path)
        model.info["cache"] = path
    return model


def load_cached(scene: Optional[PathLike], params: Optional[PairGSParams] = None, cache_dir: Optional[str] = None,
                files: Optional[SceneFiles] = None) -> SegmentationModel:
    """The cached model of ``scene`` for ``params``; PairGSError when none is built or it is stale."""
    params = params or PairGSParams()
    files = files or discover(scene)
    check_files(files)
    cache_dir = cache_dir or default_cache_dir(files)
    check_cache_dir(cache_dir, write=False)
    path = cache_path(cache_dir, files, params)
    if os.path.isdir(path):
        raise PairGSError("a folder is where the model file belongs; remove it and run 'pairgs build'", path)
    if not os.path.exists(path):
        raise PairGSError(_no_model(scene_models(cache_dir, files), params), files.root or scene)
    try:
        model = SegmentationModel.load(path)
    except PairGSError as exc:
        raise PairGSError(f"unreadable model cache (run 'pairgs build' to rebuild it): {exc.message}",
                          path) from None
    if model.key != cache_key(params, file_hashes(input_files(files), model.input_hashes)):
        raise PairGSError("the cached model is stale (inputs, parameters or algorithm version changed); "
                          "run 'pairgs build' again", path)
    model.info["cache"] = path
    return model


def _no_model(models: List[dict], params: PairGSParams) -> str:
    """Why no model answers: none is built, or which parameters the built ones differ in."""
    if not models:
        return "no model built yet; run 'pairgs build' first"
    asked = params.to_dict()
    described = []
    for model in models[:3]:
        built = model["params"].to_dict()
        described.append(" ".join(f"{name}={built[name]!r} (asked {asked[name]!r})"
                                  for name in built if built[name] != asked[name]))
    return (f"no model built for these parameters; the {len(models)} built differ in: {'; '.join(described)} "
            "('pairgs models SCENE' lists them; build these with 'pairgs build')")


def remembered_params(files: SceneFiles, cache_dir: Optional[str] = None,
                      given: Optional[Dict] = None) -> PairGSParams:
    """The parameters a scene was last built with (its newest cached model's), with ``given``
    (explicit choices) over them; the defaults with ``given`` when no model is cached."""
    models = scene_models(cache_dir or default_cache_dir(files), files)
    base = models[0]["params"].to_dict() if models else {}
    return PairGSParams.from_dict({**base, **(given or {})})


def format_timings(model: SegmentationModel) -> str:
    """The per-stage table of the paper's runtime table."""
    rows = [f"{stage:>5} {model.timings.get(stage, float('nan')):8.2f} s" for stage in STAGES]
    total = sum(model.timings.get(stage, 0.0) for stage in STAGES)
    return "\n".join(["stage  seconds"] + rows + [f"total {total:8.2f} s"])
