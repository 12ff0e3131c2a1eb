"""The target metrics of ``pairgs eval``: the cloud a robot receives, against the ground truth.

Every method's answer is scored as published — PairGS's through
:meth:`~pairgs_ros.answer.LoadedScene.answer`, the baselines' selections through the same
:func:`~pairgs_ros.target.make_target`, both with the default target options — so that the
figures are those of the cloud ``pairgs query --out`` writes. The truth is the surface of the
named object or part: its Gaussians at least :data:`SURFACE_OPACITY` opaque. Near-transparent
ones (fuzz just outside the surface, remnants under it, as a trained capture keeps) give a
planner no surface to grasp and hide none, so, like boundary noise, they count neither for nor
against a method in the IoU and in the truth the coverage is measured over (a target point covers
whatever its opacity: the planner receives it). Per present query:

- ``precision``: the share of target points on the named object or part (boundary noise counts
  as wrong: a planner cannot tell it apart; a near-transparent Gaussian counts by its label);
- ``target_iou3d``: IoU of the target with the truth, boundary noise and near-transparent
  Gaussians left out of the union;
- ``coverage``: the share of the truth's Gaussians with a target point within
  :data:`COVERAGE_M`, over the whole truth and over its lowest :data:`BASE_SHARE` of height
  (``base_coverage``: where a grasp meets the table);
- ``centroid_mm``: distance of the target's centroid from the truth's, in millimetres;
- for a query naming several things (a plural), per instance (each of its targets) the coverage
  alone: ``instance_coverage`` is the worst instance's, ``instances_found`` the share of instances
  with at least :data:`INSTANCE_FOUND` covered (a plural answer that covers one of two stacked
  blocks well covers the pair by half, and the mean coverage does not say which is missing).

Scenes are z-up and in metres (:mod:`pairgs_ros.synthetic.layout`). An empty target has no
precision and no centroid: those are averaged over answered queries and ``empty`` says how many
were not. The instance figures are averaged over the queries with several targets.
"""

from __future__ import annotations

from typing import Dict, List

import numpy as np

from .benchmark import BenchmarkScene

#: A truth Gaussian is covered when a target point lies within this (metres).
COVERAGE_M = 0.005
#: The base of an object: this share of its height, from its lowest point.
BASE_SHARE = 0.2
#: Gaussians less opaque than this are no surface (the near-transparent population of a capture).
SURFACE_OPACITY = 0.1
#: An instance of a plural is found when at least this share of its truth is covered.
INSTANCE_FOUND = 0.5
METRICS = ("precision", "target_iou3d", "coverage", "base_coverage", "centroid_mm", "instance_coverage",
           "instances_found")


def target_metrics(scene: BenchmarkScene, query: Dict, target: np.ndarray) -> Dict:
    """The metrics of the module docstring for one present query's target indices (K,)."""
    from scipy.spatial import cKDTree

    named = scene.truth(query)
    means = scene.inputs.scene.means
    surface = scene.inputs.scene.opacities >= SURFACE_OPACITY
    truth = named & surface
    chosen = np.zeros(len(truth), bool)
    chosen[target] = True
    union = (truth | (chosen & surface & ~scene.noise)).sum()
    several = len(query["targets"]) > 1
    out = {"target_points": int(chosen.sum()),
           "target_iou3d": float((truth & chosen).sum() / union) if union else 0.0, "precision": None, "centroid_mm": None, "coverage": 0.0, "base_coverage": 0.0,
           "instance_coverage": 0.0 if several else None, "instances_found": 0.0 if several else None}
    if not chosen.any() or not truth.any():
        return out
    truth_points = means[truth]
    near = cKDTree(means[chosen]).query(truth_points, distance_upper_bound=COVERAGE_M)[0] <= COVERAGE_M
    low, high = truth_points[:, 2].min(), truth_points[:, 2].max()
    base = truth_points[:, 2] <= low + BASE_SHARE * (high - low)
    out.update(precision=float(named[chosen].mean()), coverage=float(near.mean()), base_coverage=float(near[base].mean()),
               centroid_mm=float(1000 * np.linalg.norm(means[chosen].mean(0) - truth_points.mean(0))))
    if several:
        # an instance without surface Gaussians has nothing to cover: it is left out
        covered = [float(near[instance].mean()) for instance in
                   (scene.truth({**query, "targets": [one]})[truth] for one in query["targets"]) if instance.any()]
        out.update(instance_coverage=min(covered),
                   instances_found=float(np.mean(np.asarray(covered) >= INSTANCE_FOUND)))
    return out


def summarize_targets(per_query: List[Dict]) -> Dict:
    """Per kind and ``all``: the mean of each metric over the present queries that have it, and
    ``empty``, the share of present queries answered with an empty target."""
    present = [q for q in per_query if q["kind"] != "absent" and "target_iou3d" in q]
    groups = {"all": present}
    for kind in sorted({q["kind"] for q in present}):
        groups[kind] = [q for q in present if q["kind"] == kind]
    summary = {}
    for kind, items in groups.items():
        row = {}
        for metric in METRICS:
            values = [q[metric] for q in items if q[metric] is not None]
            row[metric] = float(np.mean(values)) if values else None
        row["empty"] = float(np.mean([q["target_points"] == 0 for q in items])) if items else None
        summary[kind] = row
    return summary
