"""``pairgs eval``: PairGS, its ablations and two baselines on generated scenes with ground truth.

Every method runs on every scene from the same inputs (:mod:`.benchmark`), its selections are
scored by :mod:`.scoring` (OpenGaussian's LERF-OVS 3D protocol), their published target clouds by
:mod:`.targets`, and :mod:`.report` writes the tables and figures. No method sees a query's
kind: the selection mode comes from the query text (a plural noun phrase selects several nodes)
and absent objects are rejected by the method's own rule. Two reference rows show what the
protocol gives a near-perfect answer: the ground truth's own render (``truth_render``: every
Gaussian of the targets) and, per tree method, its oracle node's render (``oracle_miou``).
"""

from __future__ import annotations

import json
import os
from typing import Dict, Optional, Sequence

from ..encoders import TextEncoder, make_encoder
from ..errors import PairGSError, PathLike
from ..io.atomic import atomic_write_text
from .ablations import ABLATIONS, run_pairgs
from .baselines import BASELINES, lang_per_gaussian, per_gaussian_features, point_cluster
from .benchmark import load_benchmark
from .report import write_cloud_gallery, write_gallery, write_report
from .scoring import ALPHA_MASK, MethodResult, bootstrap_miou, miou_by_kind, score_selection, truth_render
from .targets import target_metrics

METHODS = tuple(ABLATIONS) + BASELINES


def evaluate(scene_paths: Sequence[PathLike], out: PathLike, methods: Sequence[str] = METHODS,
             encoder: Optional[TextEncoder] = None, progress: bool = True, gallery: bool = True) -> Dict:
    """Run ``methods`` on every scene, write ``out``/results.json, report.md and the PNGs.

    ``progress`` prints one line per scene and method. Seconds are a method's own build time
    (stage IN included; the ablations share one IN run per variant, and one build per parameter
    set, and each reports its time;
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
    truth_queries = []
    for path in scene_paths:
        scene = load_benchmark(path)
        prepared = prepare(scene.inputs.scene, "cpu")
        truth_queries += truth_render(scene, prepared, os.fspath(path))
        shared: Dict = {}
        baseline_features = None
        selections_by_method = {}
        for name in methods:
            if name in ABLATIONS:
                answer = run_pairgs(scene, encoder, name, shared)
            else:
                if baseline_features is None:
                    baseline_features = per_gaussian_features(scene)
                run = lang_per_gaussian if name == "lang-per-gaussian" else point_cluster
                answer = run(scene, encoder, *baseline_features)
            result = results[name]
            result.seconds.append(answer.seconds)
            result.feature_dim = answer.feature_dim
            result.extra.setdefault("scenes", []).append({"scene": os.fspath(path), **answer.extra})
            oracles = answer.oracle_members or [None] * len(scene.queries)
            for query, selected, target, record, oracle in zip(scene.queries, answer.indices, answer.targets,
                                                               answer.per_query, oracles):
                scored = score_selection(scene, query, selected, prepared)
                if oracle is not None:
                    scored["oracle_ious"] = score_selection(scene, query, oracle, prepared)["ious"]
                if query["targets"]:
                    scored.update(target_metrics(scene, query, target))
                result.per_query.append({"scene": os.fspath(path), **scored, **record})
            selections_by_method[name] = answer
            if progress:
                print(f"  {os.path.basename(os.fspath(path))}: {name} in {answer.seconds:.1f} s", flush=True)
        if gallery and gallery_data is None:
            gallery_data = (scene, prepared, selections_by_method)
    truth_miou, truth_by_kind = miou_by_kind(truth_queries)
    report = {"methods": {name: result.summary() for name, result in results.items()},
              "truth_render": {"miou": truth_miou, "by_kind": truth_by_kind, "per_query": truth_queries},
              "scenes": [os.fspath(p) for p in scene_paths], "protocol": {"alpha_mask": ALPHA_MASK},
              "absent_rule": list(encoder.absent_rule), "raw_absent_rule": list(encoder.raw_absent_rule)}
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
        write_cloud_gallery(os.path.join(out, "targets.png"), gallery_data[0], gallery_data[2])
    return report
