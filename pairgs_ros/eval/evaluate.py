"""``pairgs eval``: PairGS, its ablations and two baselines on generated scenes with ground truth.

Protocol (OpenGaussian's LERF-OVS 3D evaluation): for every query and held-out evaluation view,
only the selected Gaussians are rendered; the mask is accumulated alpha > 0.7, compared with the
ground-truth mask of the query's targets (views where the targets are not visible are skipped).
mIoU is the mean over (view, query) pairs of the queries naming something present, mAcc@t the
share of pairs with IoU > t; the 3D score is the IoU of the selected Gaussians with the targets'
Gaussians, boundary noise excluded. Queries of kind ``absent`` name nothing in the scene: the
right answer is an empty selection (``absent_rejection``); an empty answer to a present query
counts in ``present_false_rejection``.

No method sees a query's kind: the selection mode comes from the query text (a plural noun phrase
selects several nodes) and absent objects are rejected by the method's own rule.

Methods, all from the same inputs: ``pairgs`` (full), ``pairgs-fast``, the paper's ablations, and
two baselines: ``lang-per-gaussian`` (Dr.Splat / Occam's LGS style: mask features lifted to every
Gaussian in their full dimension, per-Gaussian cosine with the query, the threshold chosen by a
sweep on the scene's own 3D IoU — a generous, ground-truth-tuned threshold, reported) and
``point-cluster`` (a weak geometric reference: k-means on centres and colours, cluster features
by averaging, the same selection and rejection rules as PairGS).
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
from ..io.atomic import atomic_path, atomic_write_text
from ..io.cameras.cameras_json import read_cameras_json
from ..io.discovery import discover
from ..io.jsonfile import read_json
from ..params import PairGSParams
from ..pipeline import SceneInputs, lift, load_inputs, run_pipeline
from ..query import QueryEngine

ABLATIONS = {
    "pairgs": {},
    "pairgs-fast": {"variant": "fast"},
    "pairgs-parts": {"part_levels": 3},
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
    except (OSError, KeyError, ValueError) as exc:
        raise PairGSError(f"unreadable ground truth ({type(exc).__name__}: {exc})", gt) from None
    entities, queries = read_json(os.path.join(gt, "entities.json")), read_json(os.path.join(path, "queries.json"))
    cameras = read_cameras_json(os.path.join(gt, "eval_cameras.json"))
    maps = []
    for camera in cameras:
        with np.load(os.path.join(gt, f"{camera.name}.npz"), allow_pickle=False) as data:
            maps.append({"object": data["object"], "entity": data["entity"]})
    inputs = load_inputs(discover(path), part_level=PairGSParams().part_feature_level)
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


@dataclass
class Selections:
    """One method's answers on one scene: the selected Gaussians per query, in query order,
    the seconds it took, and what else it reports per query and per scene."""

    indices: List[np.ndarray]
    seconds: float
    feature_dim: int
    per_query: List[Dict] = field(default_factory=list)
    extra: Dict = field(default_factory=dict)


def _tree_oracle(tree, truth: np.ndarray, valid: np.ndarray):
    """Per node its 3D IoU with ``truth`` (boundary noise not counted), (M,)."""
    sizes = np.diff(tree.member_start)
    if not len(sizes):
        return np.zeros(0)
    member_truth = truth[tree.member_index].astype(np.int64)
    member_valid = valid[tree.member_index].astype(np.int64)
    starts = tree.member_start[:-1]
    nonempty = sizes > 0
    inter = np.zeros(len(sizes))
    counted = np.zeros(len(sizes))
    inter[nonempty] = np.add.reduceat(member_truth, starts[nonempty])
    counted[nonempty] = np.add.reduceat(member_valid, starts[nonempty])
    union = truth.sum() + counted - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def _answer_all(scene, model, encoder, scores_for_oracle: bool) -> Tuple[List[np.ndarray], List[Dict]]:
    """Every query of ``scene`` through one QueryEngine: selections, and per query whether it was
    rejected and (for trees) the oracle node's 3D IoU and its rank in the score order."""
    from ..query import score_nodes

    engine = QueryEngine(model, encoder)
    valid = ~scene.noise
    selections, records = [], []
    for query in scene.queries:
        result = engine.query(query["text"])
        record = {"rejected": not result.match, "match_score": result.match_score, "nodes": result.nodes,
                  "levels": result.levels}
        if scores_for_oracle and query["targets"]:
            ious = _tree_oracle(model.tree, scene.truth(query), valid)
            scores = score_nodes(model.node_features, model.node_valid, encoder.encode([query["text"]])[0])
            oracle = int(np.argmax(ious)) if len(ious) else -1
            record.update({"oracle_iou3d": float(ious[oracle]) if oracle >= 0 else 0.0,
                           "oracle_rank": int((scores > scores[oracle]).sum()) if oracle >= 0 else -1,
                           "oracle_level": int(model.tree.level[oracle]) if oracle >= 0 else -1})
        selections.append(result.indices)
        records.append(record)
    return selections, records


def _pairgs(scene, encoder, overrides, lifted_by_variant) -> Selections:
    params = PairGSParams(**overrides)
    key = (params.variant, params.part_levels > 0)  # variants with part evidence also reconcile part masks
    if key not in lifted_by_variant:
        lifted_by_variant[key] = lift(scene.inputs, params, device="cpu", progress=False)
    model = run_pipeline(scene.inputs, params, device="cpu", progress=False, lifted=lifted_by_variant[key])
    indices, records = _answer_all(scene, model, encoder, scores_for_oracle=True)
    return Selections(indices, sum(model.timings.values()), model.node_features.shape[1], records,
                      {"nodes": len(model.tree)})


def _per_gaussian_features(scene) -> Tuple[np.ndarray, float]:
    """(N, D) float32 mask features lifted to every Gaussian in their full dimension (the
    PairGS-full lifting without any PCA), L2-normalised; zeros where no mask was seen."""
    from ..raster import ViewInput, gather_views, prepare

    started = time.perf_counter()
    views = [ViewInput(camera, level.mask_ids, level.features)
             for camera, level in zip(scene.inputs.cameras, scene.inputs.levels)]
    stats = gather_views(prepare(scene.inputs.scene, "cpu"), views, lift="full", keep_id_maps=False, progress=False)
    features = stats.lifted
    features /= np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-12)
    features[stats.lifted_weight <= 0] = 0.0
    return features, time.perf_counter() - started


def _lang_per_gaussian(scene, encoder, features, seconds) -> Selections:
    texts = encoder.encode([q["text"] for q in scene.queries])
    cosines = features @ texts.T  # (N, Q)
    thresholds = np.round(np.linspace(0.2, 0.9, 15), 3)
    present = [q for q, query in enumerate(scene.queries) if query["targets"]]
    truths = {q: scene.truth(scene.queries[q]) for q in present}
    mean_iou = []
    for threshold in thresholds:  # the sweep: the best threshold on the 3D IoU of present queries
        ious = []
        for q in present:
            chosen = cosines[:, q] >= threshold
            union = (truths[q] | (chosen & ~scene.noise)).sum()
            ious.append((truths[q] & chosen).sum() / union if union else 0.0)
        mean_iou.append(np.mean(ious))
    best = float(thresholds[int(np.argmax(mean_iou))])
    indices = [np.nonzero(cosines[:, q] >= best)[0] for q in range(len(scene.queries))]
    records = [{"rejected": len(index) == 0} for index in indices]
    return Selections(indices, seconds, features.shape[1], records, {"threshold": best})


def _point_cluster(scene, encoder, features, seconds, clusters: int = 128, seed: int = 0) -> Selections:
    from sklearn.cluster import MiniBatchKMeans

    from ..cache import SegmentationModel
    from ..tree import ClusterTree

    started = time.perf_counter()
    gaussians = scene.inputs.scene
    extent = np.ptp(gaussians.means, axis=0).max() or 1.0
    points = np.hstack([gaussians.means / extent, 0.3 * gaussians.colors])
    labels = MiniBatchKMeans(n_clusters=clusters, random_state=seed, n_init=3, batch_size=4096).fit_predict(points)
    sums = np.zeros((clusters, features.shape[1]))
    np.add.at(sums, labels, features)
    norms = np.linalg.norm(sums, axis=1, keepdims=True)
    counts = np.bincount(labels, minlength=clusters)
    # The clusters as a flat tree (all roots), so that queries go through the same selection.
    flat = ClusterTree(len(labels), parent=np.full(clusters, -1), level=np.ones(clusters, np.int64),
                       threshold=np.zeros(clusters), member_start=np.concatenate([[0], np.cumsum(counts)]),
                       member_index=np.argsort(labels, kind="stable"))
    features_c = np.where(norms > 0, sums / np.maximum(norms, 1e-12), 0.0).astype(np.float32)
    # Queries read only the tree and its features; the per-Gaussian target data stays empty.
    model = SegmentationModel(tree=flat, node_features=features_c, node_valid=norms[:, 0] > 0, encoder=encoder.name,
                              params=PairGSParams(), gaussian_weight=np.zeros(len(labels), np.float32),
                              view_centres=np.zeros((len(labels), 3), np.float32))
    indices, records = _answer_all(scene, model, encoder, scores_for_oracle=False)
    return Selections(indices, seconds + time.perf_counter() - started, features.shape[1], records,
                      {"clusters": clusters})


BOOTSTRAP_SAMPLES = 2000


def _query_sums(per_query: List[Dict]) -> Tuple[np.ndarray, np.ndarray]:
    """Per present query the sum and the number of its view IoUs (the mIoU's units)."""
    present = [q for q in per_query if q["kind"] != "absent"]
    return np.array([sum(q["ious"]) for q in present]), np.array([len(q["ious"]) for q in present])


def bootstrap_miou(per_query: List[Dict], other: Optional[List[Dict]] = None,
                   samples: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> Tuple[float, float]:
    """95 % interval of the mIoU (or of its difference with ``other``, the same queries in the
    same order) over query resamples; deterministic for a seed."""
    sums, counts = _query_sums(per_query)
    if not counts.sum():
        return 0.0, 0.0
    draws = np.random.default_rng(seed).integers(0, len(sums), size=(samples, len(sums)))
    values = sums[draws].sum(1) / np.maximum(counts[draws].sum(1), 1)
    if other is not None:
        other_sums, other_counts = _query_sums(other)
        values = values - other_sums[draws].sum(1) / np.maximum(other_counts[draws].sum(1), 1)
    low, high = np.percentile(values, [2.5, 97.5])
    return float(low), float(high)


@dataclass
class MethodResult:
    per_query: List[Dict] = field(default_factory=list)
    seconds: List[float] = field(default_factory=list)
    feature_dim: int = 0
    extra: Dict = field(default_factory=dict)

    def summary(self) -> Dict:
        present = [q for q in self.per_query if q["kind"] != "absent"]
        absent = [q for q in self.per_query if q["kind"] == "absent"]
        ious = np.array([iou for q in present for iou in q["ious"]])
        by_kind = {}
        for kind in sorted({q["kind"] for q in present}):
            kind_ious = [iou for q in present if q["kind"] == kind for iou in q["ious"]]
            by_kind[kind] = float(np.mean(kind_ious)) if kind_ious else 0.0
        return {"miou": float(ious.mean()) if len(ious) else 0.0, "miou_ci95": bootstrap_miou(self.per_query),
                "macc25": float(np.mean(ious > 0.25)) if len(ious) else 0.0,
                "macc50": float(np.mean(ious > 0.5)) if len(ious) else 0.0,
                "iou3d": float(np.mean([q["iou3d"] for q in present])) if present else 0.0,
                "absent_rejection": float(np.mean([q["rejected"] for q in absent])) if absent else None,
                "present_false_rejection": float(np.mean([q["rejected"] for q in present])) if present else 0.0,
                "by_kind": by_kind, "feature_dim": self.feature_dim,
                "seconds": float(np.mean(self.seconds)) if self.seconds else 0.0,
                "per_query": self.per_query, **self.extra}


def evaluate(scene_paths: Sequence[PathLike], out: PathLike, methods: Sequence[str] = METHODS,
             encoder: Optional[TextEncoder] = None, progress: bool = True, gallery: bool = True) -> Dict:
    """Run ``methods`` on every scene, write ``out``/results.json, report.md and the PNGs.

    ``progress`` prints one line per scene and method. Seconds are a method's own build time
    (stage IN included; the ablations share one IN run per variant and each reports its time;
    both baselines share one lifting and each reports its time).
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
                answer = _pairgs(scene, encoder, ABLATIONS[name], lifted_by_variant)
            else:
                if baseline_features is None:
                    baseline_features = _per_gaussian_features(scene)
                run = _lang_per_gaussian if name == "lang-per-gaussian" else _point_cluster
                answer = run(scene, encoder, *baseline_features)
            result = results[name]
            result.seconds.append(answer.seconds)
            result.feature_dim = answer.feature_dim
            result.extra.setdefault("scenes", []).append({"scene": os.fspath(path), **answer.extra})
            for query, selected, record in zip(scene.queries, answer.indices, answer.per_query):
                scored = score_selection(scene, query, selected, prepared)
                result.per_query.append({"scene": os.fspath(path), **scored, **record})
            selections_by_method[name] = answer.indices
            if progress:
                print(f"  {os.path.basename(os.fspath(path))}: {name} in {answer.seconds:.1f} s", flush=True)
        if gallery and gallery_data is None:
            gallery_data = (scene, prepared, selections_by_method)
    report = {"methods": {name: result.summary() for name, result in results.items()},
              "scenes": [os.fspath(p) for p in scene_paths], "protocol": {"alpha_mask": ALPHA_MASK},
              "absent_rule": list(encoder.absent_rule)}
    if "pairgs" in results:
        reference = results["pairgs"].per_query
        for name, result in results.items():
            if name != "pairgs":
                delta = report["methods"][name]["miou"] - report["methods"]["pairgs"]["miou"]
                report["methods"][name]["vs_pairgs"] = {"delta_miou": delta,
                                                        "ci95": bootstrap_miou(result.per_query, reference)}
    atomic_write_text(os.path.join(out, "results.json"), json.dumps(report, indent=1))
    write_report(report, out)
    if gallery_data is not None:
        write_gallery(os.path.join(out, "gallery.png"), *gallery_data)
    return report


# --------------------------------------------------------------------------- report


def _rate(value) -> str:
    return "—" if value is None else f"{value:.2f}"


def _table(report: Dict, names: Sequence[str]) -> List[str]:
    rows = ["| method | mIoU [95 % CI] | mAcc@0.25 | mAcc@0.5 | 3D IoU | absent rejected | present rejected | "
            "Δ mIoU vs pairgs [95 % CI] | feature dim | seconds |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        if name not in report["methods"]:
            continue
        m = report["methods"][name]
        low, high = m["miou_ci95"]
        versus = m.get("vs_pairgs")
        delta = f"{versus['delta_miou']:+.3f} [{versus['ci95'][0]:+.3f}, {versus['ci95'][1]:+.3f}]" if versus else "—"
        rows.append(f"| {name} | {m['miou']:.3f} [{low:.3f}, {high:.3f}] | {m['macc25']:.3f} | {m['macc50']:.3f} | "
                    f"{m['iou3d']:.3f} | {_rate(m['absent_rejection'])} | {_rate(m['present_false_rejection'])} | "
                    f"{delta} | {m['feature_dim']} | {m['seconds']:.1f} |")
    return rows


def _oracle_rows(method: Dict) -> List[str]:
    """Per query text (over scenes): the oracle node's 3D IoU beside the chosen selection's."""
    by_text: Dict[Tuple[str, str], List[Dict]] = {}
    for q in method["per_query"]:
        if "oracle_iou3d" in q:
            by_text.setdefault((q["kind"], q["text"]), []).append(q)
    rows = ["| query | kind | oracle node 3D IoU | chosen 3D IoU | oracle's rank by score (median) | verdict |",
            "|---|---|---|---|---|---|"]
    for (kind, text), items in sorted(by_text.items()):
        oracle = float(np.mean([q["oracle_iou3d"] for q in items]))
        chosen = float(np.mean([q["iou3d"] for q in items]))
        rank = float(np.median([q["oracle_rank"] for q in items]))
        verdict = "tree lacks the node" if oracle < 0.5 else "selection misses it" if chosen < oracle - 0.1 else "found"
        rows.append(f"| {text} | {kind} | {oracle:.2f} | {chosen:.2f} | {rank:g} | {verdict} |")
    return rows


def write_report(report: Dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = report["methods"]
    rule = report.get("absent_rule")
    lines = ["# PairGS benchmark report", "",
             f"Scenes: {', '.join(os.path.basename(s) for s in report['scenes'])}. Generated by `pairgs synth`: real "
             "meshes, **emulated SAM masks and CLIP features** (docs/eval/emulation.md). Protocol: render the "
             f"selection on each held-out view, mask = alpha > {ALPHA_MASK}, IoU with the ground truth per (view, "
             "query); mIoU over queries naming a present object, 95 % intervals by bootstrap over queries. "
             f"Absent objects are rejected by the encoder's rule {rule[0]} ≥ {rule[1]:g} (lang-per-gaussian: "
             "by its threshold)." if rule else "", "",
             "## Methods (as the paper's Table 1)", ""] + _table(report, MAIN_TABLE)
    lines += ["", "## Ablations", ""] + _table(report, [n for n in ABLATIONS])
    kinds = sorted({k for m in methods.values() for k in m["by_kind"]})
    lines += ["", "## mIoU by query kind", "", "| method | " + " | ".join(kinds) + " |",
              "|---|" + "---|" * len(kinds)]
    for name, m in methods.items():
        lines.append(f"| {name} | " + " | ".join(f"{m['by_kind'][k]:.3f}" if k in m["by_kind"] else "—"
                                                 for k in kinds) + " |")
    if "pairgs" in methods:
        lines += ["", "## Tree or selection (pairgs)", "",
                  "The oracle node is the single tree node with the best 3D IoU: when it is poor the tree has no "
                  "such cluster (granularity); when it is good but the chosen selection is not, the selection "
                  "missed it.", ""] + _oracle_rows(methods["pairgs"])
    for name, m in methods.items():
        thresholds = [s["threshold"] for s in m.get("scenes", []) if "threshold" in s]
        if thresholds:
            lines.append(f"\n{name}: thresholds chosen by the sweep per scene: {', '.join(map(str, thresholds))}.")
    lines += ["", "![mIoU per method](miou.png)", "", "![gallery](gallery.png)", ""]
    atomic_write_text(os.path.join(out, "report.md"), "\n".join(lines))
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(methods) + 1.2))
    names = list(methods)
    values = [methods[n]["miou"] for n in names]
    errors = np.array([[v - methods[n]["miou_ci95"][0], methods[n]["miou_ci95"][1] - v] for n, v in zip(names, values)]).T
    ax.barh(names, values, xerr=errors, capsize=3,
            color=["#d84b3b" if n.startswith("pairgs") else "#3b7dd8" if n in BASELINES else "#999999" for n in names])
    ax.set_xlabel("mIoU (95 % interval over queries)")
    ax.invert_yaxis()
    fig.tight_layout()
    with atomic_path(os.path.join(out, "miou.png")) as tmp:
        fig.savefig(tmp, dpi=110)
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------- suites

#: ``ci``: one tiny scene that checks the machinery (it measures nothing); ``regression``: the
#: mid-size scene of the test suite's quality check; ``dev``: the seeds methods are tuned on;
#: ``fresh``: seeds kept apart to check the dev figures on scenes nobody tuned on.
SUITES = {
    "ci": {"seeds": [0], "options": {"n_gaussians": 15000, "train_views": 12, "eval_views": 2, "width": 128,
                                     "height": 96}},
    "regression": {"seeds": [5], "options": {"n_gaussians": 100000, "train_views": 60, "eval_views": 4}},
    "dev": {"seeds": list(range(8)), "options": {}},
    "fresh": {"seeds": list(range(100, 108)), "options": {}},
}


def suite_scenes(suite: str, folder: str, encoder: TextEncoder) -> List[str]:
    """Generate (or reuse) the suite's scenes under ``folder``."""
    from ..synthetic.tabletop import SynthOptions, generate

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
