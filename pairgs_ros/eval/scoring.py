"""How ``pairgs eval`` scores a selection and sums up a method (OpenGaussian's LERF-OVS 3D protocol).

For every query and held-out evaluation view, only the selected Gaussians are rendered; the mask
is accumulated alpha > :data:`ALPHA_MASK`, compared with the ground-truth mask of the query's
targets (views where the targets are not visible are skipped). mIoU is the mean over (view,
query) pairs of the queries naming something present, mAcc@t the share of pairs with IoU > t;
the 3D score is the IoU of the selected Gaussians with the targets' Gaussians, boundary noise
excluded. The truth's own render (:func:`truth_render`: every Gaussian of the query's targets,
scored alike) is what the protocol gives the exact answer, a reference rather than a bound. Queries of kind ``absent`` name nothing in the scene: the right answer is an empty
selection (``absent_rejection``); an empty answer to a present query counts in
``present_false_rejection``, also per scene size (Gaussians), except a part query answered with
nothing because the tree has no node for the part (the answer says so; ``parts_without_node``).
Intervals are bootstrapped over queries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .benchmark import BenchmarkScene
from .targets import summarize_targets

ALPHA_MASK = 0.7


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
            "points": int(len(selected)), "gaussians": int(len(scene.entity))}


def truth_render(scene: BenchmarkScene, prepared, path: str) -> List[Dict]:
    """Per present query of ``scene`` (from ``path``) the 2D IoUs of its ground-truth selection
    itself, every Gaussian of its targets rendered and thresholded like a method's selection: what
    the protocol gives the exact answer (Gaussians overhanging the silhouette cost it, and so do
    parts other objects hide in a view, as the selection is rendered alone)."""
    return [{"scene": path, **score_selection(scene, query, np.nonzero(scene.truth(query))[0], prepared)}
            for query in scene.queries if query["targets"]]


def miou_by_kind(per_query: List[Dict], key: str = "ious") -> Tuple[float, Dict[str, float]]:
    """The mIoU over the present queries' view IoUs under ``key`` (queries without it left out),
    and the same per query kind."""
    present = [q for q in per_query if q["kind"] != "absent" and key in q]
    ious = [iou for q in present for iou in q[key]]
    by_kind = {}
    for kind in sorted({q["kind"] for q in present}):
        kind_ious = [iou for q in present if q["kind"] == kind for iou in q[key]]
        by_kind[kind] = float(np.mean(kind_ious)) if kind_ious else 0.0
    return (float(np.mean(ious)) if ious else 0.0), by_kind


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


def _falsely_rejected(query: Dict) -> bool:
    """A present query answered with nothing, unless it names a part the tree has no node for and
    the answer says so (an empty answer with its reason is the right one there)."""
    return query["rejected"] and not (query["kind"] == "part" and query.get("no_part_node", False))


def _rejection_by_size(present: List[Dict]) -> Dict[str, float]:
    """Share of the present-object queries falsely rejected, per scene size (Gaussians): the
    absent-object rule's false rejections grow as a smaller scene's node features get noisier."""
    sizes = sorted({q["gaussians"] for q in present if "gaussians" in q})
    return {str(size): float(np.mean([_falsely_rejected(q) for q in present if q.get("gaussians") == size]))
            for size in sizes}


@dataclass
class MethodResult:
    """One method's scored queries and build seconds over all scenes; :meth:`summary` sums them up."""

    per_query: List[Dict] = field(default_factory=list)
    seconds: List[float] = field(default_factory=list)
    feature_dim: int = 0
    extra: Dict = field(default_factory=dict)

    def summary(self) -> Dict:
        present = [q for q in self.per_query if q["kind"] != "absent"]
        absent = [q for q in self.per_query if q["kind"] == "absent"]
        parts = [q for q in present if q["kind"] == "part"]
        ious = np.array([iou for q in present for iou in q["ious"]])
        miou, by_kind = miou_by_kind(present)
        oracle = {}
        if any("oracle_ious" in q for q in present):
            oracle["oracle_miou"], oracle["oracle_by_kind"] = miou_by_kind(present, "oracle_ious")
        return {"miou": miou, "miou_ci95": bootstrap_miou(self.per_query),
                "macc25": float(np.mean(ious > 0.25)) if len(ious) else 0.0,
                "macc50": float(np.mean(ious > 0.5)) if len(ious) else 0.0,
                "iou3d": float(np.mean([q["iou3d"] for q in present])) if present else 0.0,
                "absent_rejection": float(np.mean([q["rejected"] for q in absent])) if absent else None,
                "present_false_rejection": float(np.mean([_falsely_rejected(q) for q in present])) if present else 0.0,
                "parts_without_node": float(np.mean([q.get("no_part_node", False) for q in parts])) if parts else None,
                "present_false_rejection_by_size": _rejection_by_size(present),
                "by_kind": by_kind, "targets": summarize_targets(self.per_query), "feature_dim": self.feature_dim,
                "seconds": float(np.mean(self.seconds)) if self.seconds else 0.0,
                **oracle, "per_query": self.per_query, **self.extra}
