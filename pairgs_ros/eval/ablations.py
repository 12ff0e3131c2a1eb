"""PairGS and its ablations in ``pairgs eval``: the paper's pipeline with one setting changed each,
and the answer path with target completion, ancestor promotion or feature centring switched off."""

from __future__ import annotations

from typing import Dict

from ..answer import AnswerSettings
from ..params import PairGSParams
from ..pipeline import lift, run_pipeline
from ..target import TargetOptions
from .benchmark import BenchmarkScene, Selections, answer_queries

ABLATIONS = {
    "pairgs": {},
    "pairgs-fast": {"variant": "fast"},
    "pairgs-parts": {"part_levels": 3},
    "no-completion": {},
    "no-promotion": {},
    "no-centring": {},
    "centre-index-only": {"index_mode": "center"},
    "no-contribution": {"use_contribution": False},
    "undirected-knn": {"edge_mode": "undirected"},
    "mutual-knn": {"edge_mode": "mutual"},
    "no-scaled-position": {"scale_position": False},
    "single-level-dbscan": {"clustering": "dbscan"},
    "hdbscan": {"clustering": "hdbscan"},
    "id-map-view-check": {"view_check": "id-map"},
}
#: Ablations of the answer path rather than of the build: their answer settings.
ANSWER_ABLATIONS = {"no-completion": AnswerSettings(target=TargetOptions(target_complete=False)),
                    "no-promotion": AnswerSettings(ancestor_tolerance=0.0),
                    "no-centring": AnswerSettings(centred=False)}


def run_pairgs(scene: BenchmarkScene, encoder, name: str, shared: Dict) -> Selections:
    """The ablation ``name`` on ``scene``; ``shared`` holds the stage IN runs and the models of
    the runs that lift or build alike (each reports its own build time)."""
    params = PairGSParams(**ABLATIONS[name])
    key = (params.variant, params.part_levels > 0)  # variants with part evidence also reconcile part masks
    if key not in shared:
        shared[key] = lift(scene.inputs, params, device="cpu", progress=False)
    if params not in shared:
        shared[params] = run_pipeline(scene.inputs, params, device="cpu", progress=False, lifted=shared[key])
    model = shared[params]
    settings = ANSWER_ABLATIONS.get(name, AnswerSettings())
    indices, targets, records = answer_queries(scene, model, encoder, scores_for_oracle=True, settings=settings)
    oracles = [model.tree.members(r["oracle_node"]) if r.get("oracle_node", -1) >= 0 else None for r in records]
    return Selections(indices, targets, sum(model.timings.values()), model.node_features.shape[1], records,
                      {"nodes": len(model.tree)}, oracles)
