"""The PairGS pipeline: IN → SP → PA → HC → SR with timings, progress and an on-disk cache.

``build(scene, params)`` returns a :class:`SegmentationModel` (the cluster tree and one feature
per node); ``QueryEngine`` answers text queries on it. A built model is cached under a key
hashed from the input files' contents and the parameters, written atomically; a corrupt or stale
cache file is rebuilt with a warning.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from .discovery import SceneFiles, discover, read_cameras
from .errors import PairGSError, PathLike
from .features import LEVEL_NAMES, FeatureLevel, read_language_features
from .graph import EDGE_MODES, affinity, centre_only_codes, fit_pca, knn_edges, node_descriptors
from .io_utils import atomic_path
from .query import (CANONICAL_NEGATIVES, QueryResult, TextEncoder, check_encoder, check_query, score_nodes,
                    select)
from .raster import ViewInput, gather_views, prepare
from .raster.conventions import INVISIBLE
from .raster.stats import resolve_device
from .refine import refine
from .scene import GaussianScene, read_ply
from .tree import ClusterTree, hdbscan_tree, single_level_dbscan, tree_dbscan

MODEL_FORMAT = "pairgs-model/1"
STAGES = ("IN", "SP", "PA", "HC", "SR")
VARIANTS = ("full", "fast")
CLUSTERINGS = ("tree", "dbscan", "hdbscan")
INDEX_MODES = ("max", "center")


@dataclass(frozen=True)
class PairGSParams:
    """Every knob of the method, validated; the defaults are the paper's.

    ``variant`` full lifts by contribution (PairGS), fast by projected centre (PairGS-Fast).
    The ablation switches (``edge_mode``, ``index_mode``, ``use_contribution``,
    ``scale_position``, ``clustering``) reproduce the paper's ablation table.
    """

    variant: str = "full"
    feature_level: int = 0
    pca_dim: int = 6
    k: int = 10
    lambda_sample: int = 20000
    theta_min: float = 0.6
    theta_max: float = 0.99
    levels: int = 10
    rho_min: float = 0.5
    tau_iou: float = 0.5
    near: float = 0.01
    edge_mode: str = "directed"
    index_mode: str = "max"
    use_contribution: bool = True
    scale_position: bool = True
    clustering: str = "tree"
    seed: int = 0

    def __post_init__(self):
        choices = {"variant": VARIANTS, "edge_mode": EDGE_MODES, "index_mode": INDEX_MODES,
                   "clustering": CLUSTERINGS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise PairGSError(f"parameter {name}={getattr(self, name)!r}: choose one of {', '.join(allowed)}")
        if self.feature_level not in range(len(LEVEL_NAMES)):
            raise PairGSError(f"parameter feature_level={self.feature_level}: choose 0..3 ({'/'.join(LEVEL_NAMES)})")
        for name in ("pca_dim", "k", "lambda_sample", "levels"):
            if int(getattr(self, name)) < 1:
                raise PairGSError(f"parameter {name}={getattr(self, name)} must be >= 1")
        if not 0 <= self.theta_min < self.theta_max <= 1:
            raise PairGSError(f"parameters theta_min={self.theta_min}, theta_max={self.theta_max}: "
                              "need 0 <= theta_min < theta_max <= 1")
        if not 0 <= self.rho_min <= 1 or not 0 < self.tau_iou <= 1 or not self.near > 0:
            raise PairGSError("parameters rho_min in [0, 1], tau_iou in (0, 1] and near > 0 are required")

    @property
    def thresholds(self) -> np.ndarray:
        return np.linspace(self.theta_min, self.theta_max, self.levels)

    def to_dict(self) -> Dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Dict) -> "PairGSParams":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise PairGSError(f"unknown PairGS parameter(s): {', '.join(unknown)}")
        return cls(**values)


@dataclass
class SegmentationModel:
    """A built scene: the cluster tree and a feature per node.

    Attributes
    ----------
    tree : ClusterTree over the scene's Gaussians
    node_features : (M, D) float32, L2-normalised (zeros where ``node_valid`` is False)
    node_valid : (M,) bool
    encoder : str, the encoder the features belong to (the scene's meta.json), or None
    timings : seconds per stage (IN, SP, PA, HC, SR)
    info : what else was measured (Gaussians, views, edges, λ, …)
    key : the cache key of the inputs and parameters
    """

    tree: ClusterTree
    node_features: np.ndarray
    node_valid: np.ndarray
    encoder: Optional[str]
    params: PairGSParams
    timings: Dict[str, float] = field(default_factory=dict)
    info: Dict = field(default_factory=dict)
    key: str = ""

    def save(self, path: PathLike) -> None:
        meta = {"format": MODEL_FORMAT, "encoder": self.encoder, "params": self.params.to_dict(),
                "timings": self.timings, "info": self.info, "key": self.key}
        with atomic_path(path) as tmp:
            np.savez(tmp, model_meta=np.array(json.dumps(meta)), node_features=self.node_features,
                     node_valid=self.node_valid, **self.tree.to_arrays("tree_"))

    @classmethod
    def load(cls, path: PathLike) -> "SegmentationModel":
        try:
            with np.load(path, allow_pickle=False) as arrays:
                meta = json.loads(str(arrays["model_meta"]))
                if meta.get("format") != MODEL_FORMAT:
                    raise PairGSError(f"not a model of format {MODEL_FORMAT}", path)
                tree = ClusterTree.from_arrays(arrays, "tree_")
                features, valid = arrays["node_features"], arrays["node_valid"]
        except PairGSError as exc:
            raise exc.with_path(path) from None
        except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError) as exc:
            raise PairGSError(f"not a readable model file ({type(exc).__name__}: {exc})", path) from None
        if len(features) != len(tree) or len(valid) != len(tree):
            raise PairGSError("model arrays disagree with the tree", path)
        return cls(tree=tree, node_features=features, node_valid=valid, encoder=meta["encoder"],
                   params=PairGSParams.from_dict(meta["params"]), timings=meta["timings"], info=meta["info"],
                   key=meta["key"])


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


def check_files(files: SceneFiles) -> None:
    """PairGSError naming the first input a build needs and the scene lacks."""
    what = {"ply": "point_cloud/iteration_*/point_cloud.ply", "cameras": "cameras.json or sparse/0",
            "features": "language_features/ folder"}
    for name, description in what.items():
        if getattr(files, name) is None:
            raise PairGSError(f"scene has no {description}", files.root or "the given paths")


def load_inputs(files: SceneFiles, feature_level: int = 0) -> SceneInputs:
    check_files(files)
    scene = read_ply(files.ply)
    features = read_language_features(files.features)
    matched = features.match(read_cameras(files.cameras))
    if not matched.views:
        raise PairGSError("no feature view matches a camera (by image name)", files.features)
    levels = [view.level(feature_level) for view in matched.views]
    return SceneInputs(files=files, scene=scene, cameras=matched.cameras, levels=levels,
                       encoder=features.encoder, dim=features.dim)


def hash_files(paths: Sequence[str]) -> str:
    """sha256 over the files' names (relative to their folder) and contents."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(os.path.basename(path).encode() + b"\0")
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 23), b""):
                digest.update(block)
    return digest.hexdigest()


def input_files(files: SceneFiles) -> List[str]:
    out = [files.ply]
    cams = files.cameras
    out += sorted(os.path.join(cams, f) for f in os.listdir(cams) if f.startswith(("cameras.", "images."))) \
        if os.path.isdir(cams) else [cams]
    feats = files.features
    out += sorted(os.path.join(feats, f) for f in os.listdir(feats) if f.endswith((".npy", ".json")))
    return out


def cache_key(files: SceneFiles, params: PairGSParams) -> str:
    digest = hashlib.sha256()
    digest.update(MODEL_FORMAT.encode())
    digest.update(hash_files(input_files(files)).encode())
    digest.update(json.dumps(params.to_dict(), sort_keys=True).encode())
    return digest.hexdigest()


def default_cache_dir(files: SceneFiles) -> str:
    """``<scene>/.pairgs_cache`` when the scene folder is writable, else a per-scene folder in
    ``$XDG_CACHE_HOME/pairgs_ros`` (or ~/.cache)."""
    root = files.root or os.path.dirname(os.path.abspath(files.ply))
    if os.access(root, os.W_OK):
        return os.path.join(root, ".pairgs_cache")
    base = os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))
    return os.path.join(base, "pairgs_ros", hashlib.sha256(os.path.abspath(root).encode()).hexdigest()[:16])


def cache_path(cache_dir: str, params: PairGSParams) -> str:
    tag = hashlib.sha256(json.dumps(params.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
    return os.path.join(cache_dir, f"model-{params.variant}-{tag}.npz")


# --------------------------------------------------------------------------- stages


class StageTimer:
    """Collects per-stage wall time, prints one line per finished stage when verbose and calls
    ``on_stage(stage)`` as each stage starts."""

    def __init__(self, verbose: bool, on_stage: Optional[Callable[[str], None]] = None):
        self.timings: Dict[str, float] = {}
        self.verbose = verbose
        self.on_stage = on_stage

    def run(self, stage: str, function, *args, **kwargs):
        if self.on_stage is not None:
            self.on_stage(stage)
        started = time.perf_counter()
        result = function(*args, **kwargs)
        self.timings[stage] = time.perf_counter() - started
        if self.verbose:
            print(f"  {stage}: {self.timings[stage]:.2f} s", flush=True)
        return result


def lift_reduced(inputs: SceneInputs, dim: int, variant: str, device="cpu", near: float = 0.01,
                 progress: bool = True, keep_id_maps: bool = True):
    """Stage IN with the mask features reduced to ``dim`` by PCA: (MultiViewStats, PCA).

    The PCA is fitted on all views' masks weighted by their pixel area and applied before
    lifting: lifting is a weighted mean, so lifting the reduced features equals reducing the
    lifted ones, and no (N, 512) array is ever formed.
    """
    tables = np.concatenate([lv.features for lv in inputs.levels])
    areas = np.concatenate([np.bincount(lv.mask_ids[lv.mask_ids >= 0].ravel(), minlength=lv.n_masks)
                            for lv in inputs.levels]).astype(np.float64)
    if len(tables) == 0 or areas.sum() <= 0:
        raise PairGSError("no masks in any view at the chosen feature level", inputs.files.features)
    pca = fit_pca(tables, dim=dim, weights=areas)
    views = [ViewInput(camera, lv.mask_ids, pca.transform(lv.features) if lv.n_masks else
                       np.zeros((0, dim), np.float32))
             for camera, lv in zip(inputs.cameras, inputs.levels)]
    stats = gather_views(prepare(inputs.scene, device), views, lift=variant, near=near, progress=progress,
                         keep_id_maps=keep_id_maps)
    return stats, pca


def _stage_in(inputs: SceneInputs, params: PairGSParams, device, progress: bool):
    return lift_reduced(inputs, params.pca_dim, params.variant, device, params.near, progress)


def _stage_sp(inputs: SceneInputs, stats, params: PairGSParams, device):
    descriptors = node_descriptors(stats.lifted, inputs.scene.means, k=params.k, sample_size=params.lambda_sample,
                                   seed=params.seed, scale=None if params.scale_position else 1.0)
    return descriptors, knn_edges(descriptors.z, k=params.k, mode=params.edge_mode, device=device)


def _stage_pa(stats, edges, params: PairGSParams, device):
    codes = stats.m_iv if params.index_mode == "max" else centre_only_codes(stats.m_iv, stats.m_center)
    weight = stats.weight if params.use_contribution else (stats.m_iv != INVISIBLE).astype(np.float32)
    return affinity(edges, codes, weight, device=device)


def _stage_hc(edges, weights, n, params: PairGSParams) -> ClusterTree:
    if params.clustering == "dbscan":
        return single_level_dbscan(edges.src, edges.dst, weights, n, k=params.k, theta=params.theta_min)
    if params.clustering == "hdbscan":
        return hdbscan_tree(edges.src, edges.dst, weights, n, min_samples=params.k)
    return tree_dbscan(edges.src, edges.dst, weights, n, k=params.k, thresholds=params.thresholds,
                       rho_min=params.rho_min)


@dataclass(frozen=True)
class Lifted:
    """Stage IN's output, reusable by runs that differ only in later stages (ablations)."""

    stats: object
    pca: object
    seconds: float


def lift(inputs: SceneInputs, params: PairGSParams, device="auto", progress: bool = True) -> Lifted:
    """Stage IN alone."""
    started = time.perf_counter()
    stats, pca = _stage_in(inputs, params, resolve_device(device), progress)
    return Lifted(stats, pca, time.perf_counter() - started)


def run_pipeline(inputs: SceneInputs, params: PairGSParams, device="auto", progress: bool = True,
                 verbose: bool = False, on_stage: Optional[Callable[[str], None]] = None,
                 lifted: Optional[Lifted] = None) -> SegmentationModel:
    """All stages on loaded inputs (no cache). ``lifted`` reuses a stage IN run with the same
    variant and feature level; its time is reported as IN."""
    device = resolve_device(device)
    timer = StageTimer(verbose, on_stage)
    if lifted is None:
        stats, pca = timer.run("IN", _stage_in, inputs, params, device, progress)
    else:
        stats, pca = lifted.stats, lifted.pca
        timer.timings["IN"] = lifted.seconds
    descriptors, edges = timer.run("SP", _stage_sp, inputs, stats, params, device)
    weights = timer.run("PA", _stage_pa, stats, edges, params, device)
    tree = timer.run("HC", _stage_hc, edges, weights, len(inputs.scene), params)
    if len(tree) == 0:
        warnings.warn("the cluster tree is empty: no Gaussian is core at the lowest threshold", stacklevel=2)
    refined = timer.run("SR", refine, tree, stats.m_iv, stats.weight, stats.id_maps,
                        [lv.mask_ids for lv in inputs.levels], lambda v: inputs.levels[v].features,
                        inputs.scene.opacities, tau=params.tau_iou, progress=progress)
    info = {"gaussians": len(inputs.scene), "views": len(inputs.cameras), "edges": int(len(edges.src)),
            "lambda": descriptors.scale, "nodes": len(tree), "device": str(device),
            "evaluations": int(stats.evaluations), "pca_explained": float(pca.explained.sum()),
            "mean_affinity": float(weights.mean()) if len(weights) else 0.0}
    return SegmentationModel(tree=tree, node_features=refined.features, node_valid=refined.valid,
                             encoder=inputs.encoder, params=params, timings=timer.timings, info=info)


def build(scene: PathLike, params: Optional[PairGSParams] = None, device="auto", cache_dir: Optional[str] = None,
          use_cache: bool = True, progress: bool = True, verbose: bool = False,
          files: Optional[SceneFiles] = None, on_stage: Optional[Callable[[str], None]] = None
          ) -> SegmentationModel:
    """Build (or load from cache) the model of the scene folder ``scene``.

    ``files`` overrides discovery (explicit PLY / cameras / features paths); ``on_stage(name)``
    is called as each stage starts (``cache`` while the inputs are hashed, ``load`` while they
    are read).
    """
    params = params or PairGSParams()
    files = files or discover(scene)
    check_files(files)
    if on_stage is not None:
        on_stage("cache")
    key = cache_key(files, params)
    path = cache_path(cache_dir or default_cache_dir(files), params)
    if use_cache and os.path.exists(path):
        try:
            cached = SegmentationModel.load(path)
            if cached.key == key:
                cached.info["cache"] = path
                return cached
            warnings.warn(f"{path}: stale cache (inputs or parameters changed); rebuilding", stacklevel=2)
        except PairGSError as exc:
            warnings.warn(f"corrupt cache, rebuilding: {exc}", stacklevel=2)
    if on_stage is not None:
        on_stage("load")
    inputs = load_inputs(files, params.feature_level)
    model = run_pipeline(inputs, params, device=device, progress=progress, verbose=verbose, on_stage=on_stage)
    model.key = key
    if use_cache:
        model.save(path)
        model.info["cache"] = path
    return model


def load_cached(scene: PathLike, params: Optional[PairGSParams] = None, cache_dir: Optional[str] = None,
                files: Optional[SceneFiles] = None) -> SegmentationModel:
    """The cached model of ``scene`` for ``params``; PairGSError when none is built or it is stale."""
    params = params or PairGSParams()
    files = files or discover(scene)
    check_files(files)
    path = cache_path(cache_dir or default_cache_dir(files), params)
    if not os.path.exists(path):
        raise PairGSError(f"no model built for these parameters (expected {path}); run 'pairgs build' first",
                          files.root or scene)
    model = SegmentationModel.load(path)
    if model.key != cache_key(files, params):
        raise PairGSError("the cached model is stale (inputs changed); run 'pairgs build' again", path)
    model.info["cache"] = path
    return model


class QueryEngine:
    """Answers text queries on a model with one encoder (the canonical negatives are encoded once)."""

    def __init__(self, model: SegmentationModel, encoder: TextEncoder):
        check_encoder(encoder, model.encoder, model.node_features.shape[1] if len(model.node_features)
                      else encoder.dim)
        self.model = model
        self.encoder = encoder
        self._negatives = None

    def query(self, text: str, mode: str = "best", min_score: Optional[float] = None, relevancy: bool = False,
              margin: float = 0.05) -> QueryResult:
        text = check_query(text)
        embedding = self.encoder.encode([text])[0]
        negatives = None
        if relevancy:
            if self._negatives is None:
                self._negatives = self.encoder.encode(list(CANONICAL_NEGATIVES))
            negatives = self._negatives
        scores = score_nodes(self.model.node_features, self.model.node_valid, embedding, negatives)
        return select(self.model.tree, scores, text, mode=mode, margin=margin, min_score=min_score)


def format_timings(model: SegmentationModel) -> str:
    """The per-stage table of the paper's runtime table."""
    rows = [f"{stage:>5} {model.timings.get(stage, float('nan')):8.2f} s" for stage in STAGES]
    total = sum(model.timings.get(stage, 0.0) for stage in STAGES)
    return "\n".join(["stage  seconds"] + rows + [f"total {total:8.2f} s"])
