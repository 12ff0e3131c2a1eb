"""``pairgs eval``: PairGS, its ablations and two baselines on generated scenes with ground truth.

Protocol (OpenGaussian's LERF-OVS 3D evaluation): for every query and held-out evaluation view,
only the selected Gaussians are rendered; the mask is accumulated alpha > 0.7, compared with the
ground-truth mask of the query's targets (views where the targets are not visible are skipped).
mIoU is the mean over (view, query) pairs, mAcc@t the share of pairs with IoU > t. The 3D score is
the IoU of the selected Gaussians with the targets' Gaussians, boundary noise excluded.

Methods, all from the same lifted inputs: ``pairgs`` (full), ``pairgs-fast``, the paper's
ablations, ``lang-per-gaussian`` (per-Gaussian cosine with a threshold chosen by a sweep on the 3D
IoU, as Dr.Splat / Occam's LGS select) and ``point-cluster`` (THGS style: k-means on centres and
colours, cluster features by averaging).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..encoders import TextEncoder, make_encoder
from ..errors import PairGSError, PathLike
from ..io.atomic import atomic_write_text
from ..io.cameras import read_cameras_json
from ..io.discovery import discover
from ..params import PairGSParams
from ..pipeline import SceneInputs, lift, lift_reduced, load_inputs, run_pipeline
from ..query import QueryEngine

ABLATIONS = {
    "pairgs": {},
    "pairgs-fast": {"variant": "fast"},
    "centre-index-only": {"index_mode": "center"},
    "no-contribution": {"use_contribution": False},
    "undirected-knn": {"edge_mode": "undirected"},
    "mutual-knn": {"edge_mode": "mutual"},
    "no-scaled-position": {"scale_position": False},
    "single-level-dbscan": {"clustering": "dbscan"},
    "hdbscan": {"clustering": "hdbscan"},
}
BASELINES = ("lang-per-gaussian", "point-cluster")
METHODS = tuple(ABLATIONS) + BASELINES
MAIN_TABLE = ("pairgs", "pairgs-fast") + BASELINES
ALPHA_MASK = 0.7
BASELINE_PCA_DIM = 64


@dataclass
class BenchmarkScene:
    """A generated scene with its ground truth (see :mod:`pairgs_ros.synth`)."""

    path: str
    inputs: SceneInputs
    entity: np.ndarray           # (N,) entity per Gaussian, −1 noise
    object: np.ndarray           # (N,) object per Gaussian, −1 noise
    noise: np.ndarray            # (N,) bool
    entities: List[Dict]
    queries: List[Dict]
    eval_cameras: list
    eval_maps: List[Dict[str, np.ndarray]]

    def truth(self, query: Dict) -> np.ndarray:
        """(N,) bool: the query's target Gaussians (parts by entity, objects by object)."""
        labels = self.entity if query["kind"] == "part" else self.object
        return np.isin(labels, query["targets"]) & ~self.noise

    def truth_mask(self, query: Dict, view: int) -> np.ndarray:
        key = "entity" if query["kind"] == "part" else "object"
        return np.isin(self.eval_maps[view][key], query["targets"])


def load_benchmark(path: PathLike) -> BenchmarkScene:
    path = os.fspath(path)
    gt = os.path.join(path, "gt")
    if not os.path.isdir(gt):
        raise PairGSError("scene has no gt/ folder (evaluate scenes made by 'pairgs synth')", path)
    try:
        with np.load(os.path.join(gt, "gaussians.npz"), allow_pickle=False) as labels:
            entity, obj, noise = labels["entity"], labels["object"], labels["noise"]
        with open(os.path.join(gt, "entities.json"), encoding="utf-8") as handle:
            entities = json.load(handle)
        with open(os.path.join(path, "queries.json"), encoding="utf-8") as handle:
            queries = json.load(handle)
    except (OSError, KeyError, ValueError) as exc:
        raise PairGSError(f"unreadable ground truth ({exc})", gt) from None
    cameras = read_cameras_json(os.path.join(gt, "eval_cameras.json"))
    maps = []
    for camera in cameras:
        with np.load(os.path.join(gt, f"{camera.name}.npz"), allow_pickle=False) as data:
            maps.append({"object": data["object"], "entity": data["entity"]})
    inputs = load_inputs(discover(path))
    if len(entity) != len(inputs.scene):
        raise PairGSError(f"gt/gaussians.npz labels {len(entity)} Gaussians, the PLY has {len(inputs.scene)}", gt)
    return BenchmarkScene(path, inputs, entity, obj, noise, entities, queries, cameras, maps)


# --------------------------------------------------------------------------- scoring


def score_selection(scene: BenchmarkScene, query: Dict, selected: np.ndarray, prepared) -> Dict:
    """2D IoUs over the evaluation views and the 3D IoU of one selection (indices)."""
    from ..raster import render

    chosen = np.zeros(len(scene.entity), bool)
    chosen[selected] = True
    truth = scene.truth(query)
    valid = ~scene.noise
    union = (truth | (chosen & valid)).sum()
    iou3d = float((truth & chosen).sum() / union) if union else 0.0
    ious = []
    for view, camera in enumerate(scene.eval_cameras):
        target = scene.truth_mask(query, view)
        if not target.any():
            continue
        if len(selected):
            _, alpha = render(prepared, camera, subset=selected)
            mask = alpha > ALPHA_MASK
        else:
            mask = np.zeros_like(target)
        ious.append(float((mask & target).sum() / (mask | target).sum()))
    return {"text": query["text"], "kind": query["kind"], "iou3d": iou3d, "ious": ious,
            "points": int(len(selected))}


# --------------------------------------------------------------------------- methods


def _pairgs_selections(scene, encoder, overrides, lifted_by_variant, progress) -> Tuple[List[np.ndarray], float]:
    params = PairGSParams(**overrides)
    if params.variant not in lifted_by_variant:
        lifted_by_variant[params.variant] = lift(scene.inputs, params, device="cpu", progress=progress)
    lifted = lifted_by_variant[params.variant]
    model = run_pipeline(scene.inputs, params, device="cpu", progress=progress, lifted=lifted)
    engine = QueryEngine(model, encoder)
    selections = [engine.query(q["text"], mode="plural" if q["kind"] == "plural" else "best").indices
                  for q in scene.queries]
    return selections, sum(model.timings.values())


def _per_gaussian_features(scene, progress):
    """Features lifted in a PCA of BASELINE_PCA_DIM dimensions (both baselines start here),
    back in the full space and normalised: f_i = lifted_i · components + mean."""
    started = time.perf_counter()
    stats, pca = lift_reduced(scene.inputs, BASELINE_PCA_DIM, "full", progress=progress, keep_id_maps=False)
    full = stats.lifted @ pca.components + pca.mean
    full /= np.maximum(np.linalg.norm(full, axis=1, keepdims=True), 1e-12)
    full[stats.lifted_weight <= 0] = 0.0
    return full.astype(np.float32), time.perf_counter() - started


def _lang_per_gaussian(scene, encoder, features, seconds):
    texts = encoder.encode([q["text"] for q in scene.queries])
    cosines = features @ texts.T  # (N, Q)
    thresholds = np.round(np.linspace(0.2, 0.9, 15), 3)
    truths = [scene.truth(query) for query in scene.queries]
    mean_iou = []
    for threshold in thresholds:  # the sweep: the best threshold on the 3D IoU, reported
        ious = []
        for q, truth in enumerate(truths):
            chosen = cosines[:, q] >= threshold
            union = (truth | (chosen & ~scene.noise)).sum()
            ious.append((truth & chosen).sum() / union if union else 0.0)
        mean_iou.append(np.mean(ious))
    best = float(thresholds[int(np.argmax(mean_iou))])
    return [np.nonzero(cosines[:, q] >= best)[0] for q in range(len(scene.queries))], seconds, {"threshold": best}


def _point_cluster(scene, encoder, features, seconds, clusters: int = 128, seed: int = 0):
    from sklearn.cluster import MiniBatchKMeans

    started = time.perf_counter()
    gaussians = scene.inputs.scene
    extent = np.ptp(gaussians.means, axis=0).max() or 1.0
    points = np.hstack([gaussians.means / extent, 0.3 * gaussians.colors])
    labels = MiniBatchKMeans(n_clusters=clusters, random_state=seed, n_init=3, batch_size=4096).fit_predict(points)
    sums = np.zeros((clusters, features.shape[1]))
    np.add.at(sums, labels, features)
    norms = np.linalg.norm(sums, axis=1, keepdims=True)
    cluster_features = np.where(norms > 0, sums / np.maximum(norms, 1e-12), 0.0)
    members = [np.nonzero(labels == c)[0] for c in range(clusters)]
    texts = encoder.encode([q["text"] for q in scene.queries])
    selections = []
    for query, text in zip(scene.queries, texts):
        scores = cluster_features @ text
        order = np.argsort(-scores)
        picked = [order[0]]
        if query["kind"] == "plural":
            picked += [c for c in order[1:] if scores[c] >= scores[order[0]] - 0.05]
        selections.append(np.concatenate([members[c] for c in picked]))
    return selections, seconds + time.perf_counter() - started, {"clusters": clusters}


@dataclass
class MethodResult:
    per_query: List[Dict] = field(default_factory=list)
    seconds: List[float] = field(default_factory=list)
    extra: Dict = field(default_factory=dict)

    def summary(self) -> Dict:
        ious = [iou for q in self.per_query for iou in q["ious"]]
        return {"miou": float(np.mean(ious)) if ious else 0.0,
                "macc25": float(np.mean(np.array(ious) > 0.25)) if ious else 0.0,
                "macc50": float(np.mean(np.array(ious) > 0.5)) if ious else 0.0,
                "iou3d": float(np.mean([q["iou3d"] for q in self.per_query])) if self.per_query else 0.0,
                "seconds": float(np.mean(self.seconds)) if self.seconds else 0.0,
                "per_query": self.per_query, **self.extra}


def evaluate(scene_paths: Sequence[PathLike], out: PathLike, methods: Sequence[str] = METHODS,
             encoder: Optional[TextEncoder] = None, progress: bool = True, gallery: bool = True) -> Dict:
    """Run ``methods`` on every scene, write ``out``/results.json, report.md and the PNGs.

    ``progress`` prints one line per scene and method. Seconds are a method's own build time
    (stage IN included; the ablations share one IN run per variant and each reports its time).
    """
    from ..raster import prepare

    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise PairGSError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
    out = os.fspath(out)
    os.makedirs(out, exist_ok=True)
    encoder = encoder or make_encoder("minilm")
    results = {name: MethodResult() for name in methods}
    gallery_data = None
    for path in scene_paths:
        scene = load_benchmark(path)
        prepared = prepare(scene.inputs.scene, "cpu")
        lifted_by_variant: Dict = {}
        baseline_features = None
        selections_by_method = {}
        for name in methods:
            if name in ABLATIONS:
                selections, seconds = _pairgs_selections(scene, encoder, ABLATIONS[name], lifted_by_variant, False)
                extra = {}
            else:
                if baseline_features is None:
                    baseline_features = _per_gaussian_features(scene, False)
                features, lift_seconds = baseline_features
                run = _lang_per_gaussian if name == "lang-per-gaussian" else _point_cluster
                selections, seconds, extra = run(scene, encoder, features, lift_seconds)
            results[name].seconds.append(seconds)
            results[name].extra.setdefault("scenes", []).append({"scene": os.fspath(path), **extra})
            for query, selected in zip(scene.queries, selections):
                scored = score_selection(scene, query, selected, prepared)
                results[name].per_query.append({"scene": os.fspath(path), **scored})
            selections_by_method[name] = selections
            if progress:
                print(f"  {os.path.basename(os.fspath(path))}: {name} in {seconds:.1f} s", flush=True)
        if gallery and gallery_data is None:
            gallery_data = (scene, prepared, selections_by_method)
    report = {"methods": {name: result.summary() for name, result in results.items()},
              "scenes": [os.fspath(p) for p in scene_paths], "protocol": {"alpha_mask": ALPHA_MASK}}
    atomic_write_text(os.path.join(out, "results.json"), json.dumps(report, indent=1))
    write_report(report, out)
    if gallery_data is not None:
        write_gallery(os.path.join(out, "gallery.png"), *gallery_data)
    return report


# --------------------------------------------------------------------------- report


def _table(report: Dict, names: Sequence[str]) -> List[str]:
    rows = ["| method | mIoU | mAcc@0.25 | mAcc@0.5 | 3D IoU | seconds |", "|---|---|---|---|---|---|"]
    for name in names:
        if name in report["methods"]:
            m = report["methods"][name]
            rows.append(f"| {name} | {m['miou']:.3f} | {m['macc25']:.3f} | {m['macc50']:.3f} | {m['iou3d']:.3f} | "
                        f"{m['seconds']:.1f} |")
    return rows


def write_report(report: Dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = report["methods"]
    lines = ["# PairGS benchmark report", "",
             f"Scenes: {', '.join(report['scenes'])}. Generated by `pairgs synth`: real meshes, **emulated SAM "
             "masks and CLIP features** (see README). Protocol: render the selection on each held-out view, "
             f"mask = alpha > {ALPHA_MASK}, IoU with the ground truth per (view, query).", "",
             "## Methods (as the paper's Table 1)", ""] + _table(report, MAIN_TABLE)
    lines += ["", "## Ablations", ""] + _table(report, [n for n in ABLATIONS])
    kinds = sorted({q["kind"] for m in methods.values() for q in m["per_query"]})
    lines += ["", "## mIoU by query kind", "", "| method | " + " | ".join(kinds) + " |",
              "|---|" + "---|" * len(kinds)]
    for name, m in methods.items():
        cells = []
        for kind in kinds:
            ious = [i for q in m["per_query"] if q["kind"] == kind for i in q["ious"]]
            cells.append(f"{np.mean(ious):.3f}" if ious else "—")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for name, m in methods.items():
        for scene in m.get("scenes", []):
            if "threshold" in scene:
                lines.append(f"\n{name}: threshold {scene['threshold']} chosen by the sweep on {scene['scene']}.")
    lines += ["", "![mIoU per method](miou.png)", "", "![gallery](gallery.png)", ""]
    atomic_write_text(os.path.join(out, "report.md"), "\n".join(lines))
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(methods) + 1.2))
    names = list(methods)
    ax.barh(names, [methods[n]["miou"] for n in names],
            color=["#d84b3b" if n.startswith("pairgs") else "#3b7dd8" if n in BASELINES else "#999999" for n in names])
    ax.set_xlabel("mIoU")
    ax.invert_yaxis()
    fig.tight_layout()
    fig.savefig(os.path.join(out, "miou.png"), dpi=110)
    plt.close(fig)


def write_gallery(path: str, scene: BenchmarkScene, prepared, selections: Dict[str, List[np.ndarray]],
                  columns: Sequence[str] = ("pairgs",) + BASELINES) -> None:
    """Per query one row: ground truth, then each method's selection, on the first eval view
    where the target is visible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..raster import overlay, render

    columns = [c for c in columns if c in selections]
    rows = []
    for q, query in enumerate(scene.queries):
        views = [v for v in range(len(scene.eval_cameras)) if scene.truth_mask(query, v).any()]
        if views:
            rows.append((q, views[0]))
    if not rows or not scene.eval_cameras:
        return
    fig, axes = plt.subplots(len(rows), len(columns) + 1, figsize=(2.2 * (len(columns) + 1), 1.8 * len(rows)),
                             squeeze=False)
    for r, (q, view) in enumerate(rows):
        camera = scene.eval_cameras[view]
        rgb, alpha = render(prepared, camera)
        images = [overlay(rgb, alpha, scene.truth_mask(scene.queries[q], view).astype(np.float32),
                          color=(0.1, 0.9, 0.2))]
        for name in columns:
            selected = selections[name][q]
            sel_alpha = render(prepared, camera, subset=selected)[1] if len(selected) else np.zeros_like(alpha)
            images.append(overlay(rgb, alpha, sel_alpha))
        titles = ["ground truth"] + list(columns)
        for c, image in enumerate(images):
            axes[r, c].imshow(np.clip(image, 0, 1))
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(titles[c], fontsize=8)
        axes[r, 0].set_ylabel(scene.queries[q]["text"], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------- suites

SUITES = {
    "ci": {"seeds": [0], "options": {"n_gaussians": 15000, "train_views": 12, "eval_views": 2, "width": 128,
                                     "height": 96}},
    "dev": {"seeds": [0, 1, 2], "options": {}},
}


def suite_scenes(suite: str, folder: str, encoder: TextEncoder) -> List[str]:
    """Generate (or reuse) the suite's scenes under ``folder``."""
    from .synth import SynthOptions, generate

    if suite not in SUITES:
        raise PairGSError(f"unknown suite {suite!r}; choose one of {', '.join(SUITES)}")
    spec = SUITES[suite]
    paths = []
    for seed in spec["seeds"]:
        path = os.path.join(folder, f"{suite}_seed{seed}")
        if not os.path.isfile(os.path.join(path, "queries.json")):
            generate(path, seed=seed, options=SynthOptions(**spec["options"]), encoder=encoder, force=True)
        paths.append(path)
    return paths


def default_suite_folder() -> str:
    return os.path.join(tempfile.gettempdir(), "pairgs-bench-scenes")
