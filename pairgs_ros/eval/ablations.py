"""PairGS and its ablations in ``pairgs eval``: the paper's pipeline with one setting changed each."""

from __future__ import annotations

from typing import Dict

from ..params import PairGSParams
from ..pipeline import lift, run_pipeline
from .benchmark import BenchmarkScene, Selections, answer_queries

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


def run_pairgs(scene: BenchmarkScene, encoder, overrides: Dict, lifted_by_variant: Dict) -> Selections:
    """PairGS with ``overrides`` of its parameters on ``scene``; stage IN is shared through
    ``lifted_by_variant`` by the runs that lift alike."""
    params = PairGSParams(**overrides)
    key = (params.variant, params.part_levels > 0)  # variants with part evidence also reconcile part masks
    if key not in lifted_by_variant:
        lifted_by_variant[key] = lift(scene.inputs, params, device="cpu", progress=False)
    model = run_pipeline(scene.inputs, params, device="cpu", progress=False, lifted=lifted_by_variant[key])
    indices, targets, records = answer_queries(scene, model, encoder, scores_for_oracle=True)
    return Selections(indices, targets, sum(model.timings.values()), model.node_features.shape[1], records,
                      {"nodes": len(model.tree)})
