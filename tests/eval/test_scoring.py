import numpy as np

from pairgs_ros.eval.benchmark import load_benchmark
from pairgs_ros.eval.scoring import MethodResult, bootstrap_miou, score_selection
from pairgs_ros.raster import prepare


def test_scoring_the_truth_and_nothing(ci_scene):
    scene = load_benchmark(ci_scene)
    prepared = prepare(scene.inputs.scene, "cpu")
    query = next(q for q in scene.queries if q["kind"] == "object" and q["text"] == "mug")
    truth = np.nonzero(scene.truth(query))[0]
    perfect = score_selection(scene, query, truth, prepared)
    assert perfect["iou3d"] == 1.0 and perfect["ious"] and min(perfect["ious"]) > 0.6
    empty = score_selection(scene, query, np.zeros(0, np.int64), prepared)
    assert empty["iou3d"] == 0.0 and max(empty["ious"]) == 0.0
    assert perfect["gaussians"] == len(scene.entity)


def test_false_rejections_are_reported_per_scene_size():
    def query(kind, size, rejected):
        return {"kind": kind, "gaussians": size, "rejected": rejected, "ious": [0.5], "iou3d": 0.5}

    result = MethodResult(per_query=[query("object", 20000, True), query("part", 20000, False),
                                     query("object", 200000, False), query("absent", 20000, True)])
    summary = result.summary()
    assert summary["present_false_rejection_by_size"] == {"20000": 0.5, "200000": 0.0}
    assert summary["present_false_rejection"] == 1 / 3 and summary["absent_rejection"] == 1.0


def test_a_part_answered_with_no_node_and_its_reason_is_not_a_false_rejection():
    def query(kind, no_part_node):
        return {"kind": kind, "gaussians": 20000, "rejected": True, "no_part_node": no_part_node, "ious": [0.0],
                "iou3d": 0.0}

    # "mug handle" without a node is answered rightly; "a rabbit figurine" taken for a part is not.
    summary = MethodResult(per_query=[query("part", True), query("object", True), query("part", False),
                                      query("paraphrase", False)]).summary()
    assert summary["present_false_rejection"] == 0.75 and summary["parts_without_node"] == 0.5
    assert summary["present_false_rejection_by_size"] == {"20000": 0.75}


def test_bootstrap_interval_pools_view_ious_and_ignores_absent_queries():
    per_query = [{"kind": "object", "ious": [0.2, 0.4]}, {"kind": "part", "ious": [0.9]},
                 {"kind": "object", "ious": [0.5, 0.7, 0.6]}, {"kind": "absent", "ious": [0.0, 0.0]}]
    low, high = bootstrap_miou(per_query)
    pooled = (0.2 + 0.4 + 0.9 + 0.5 + 0.7 + 0.6) / 6
    assert 0.3 <= low < pooled < high <= 0.9  # between the all-first and the all-part resamples
    assert bootstrap_miou(per_query) == (low, high)  # deterministic for a seed
    assert bootstrap_miou(per_query, per_query) == (0.0, 0.0)  # a method against itself
    better = [dict(q, ious=[iou + 0.1 for iou in q["ious"]]) for q in per_query]
    np.testing.assert_allclose(bootstrap_miou(better, per_query), (0.1, 0.1))
    assert bootstrap_miou([{"kind": "absent", "ious": []}]) == (0.0, 0.0)


def test_the_truth_render_is_the_ceiling_a_perfect_answer_scores(ci_scene):
    import dataclasses

    from pairgs_ros.raster import render
    from pairgs_ros.eval.scoring import ALPHA_MASK, miou_by_kind, truth_render

    scene = load_benchmark(ci_scene)
    prepared = prepare(scene.inputs.scene, "cpu")
    queries = [next(q for q in scene.queries if q["kind"] == kind) for kind in ("object", "part")]
    # Ground-truth masks drawn from the truth's own render: its ceiling is then exactly 1 in every view,
    # and a ceiling that renders other Gaussians (the part's whole object, say) or thresholds otherwise is not.
    maps = []
    for camera in scene.eval_cameras:
        view = {}
        for query, key in zip(queries, ("object", "entity")):
            alpha = render(prepared, camera, subset=np.nonzero(scene.truth(query))[0])[1]
            view[key] = np.where(alpha > ALPHA_MASK, query["targets"][0], -1)
        maps.append(view)
    exact = dataclasses.replace(scene, queries=queries + [{"text": "a spoon", "kind": "absent", "targets": []}],
                                eval_maps=maps)
    rows = truth_render(exact, prepared, "s")
    assert [(q["kind"], q["scene"]) for q in rows] == [("object", "s"), ("part", "s")]
    assert all(q["ious"] and q["ious"] == [1.0] * len(q["ious"]) for q in rows)
    assert miou_by_kind(rows) == (1.0, {"object": 1.0, "part": 1.0})
    # On the scene's own masks the same selection falls short of 1: the ceiling is a measurement.
    assert miou_by_kind(truth_render(scene, prepared, "s"))[0] < 1.0


def test_the_oracle_node_render_is_summed_up_by_kind_beside_the_selection():
    queries = [{"scene": "s", "text": "mug", "kind": "object", "iou3d": 0.5, "ious": [0.4, 0.6], "rejected": False,
                "oracle_ious": [0.8, 1.0]},
               {"scene": "s", "text": "handle", "kind": "part", "iou3d": 0.0, "ious": [0.0], "rejected": False,
                "oracle_ious": [0.3]},
               {"scene": "s", "text": "a spoon", "kind": "absent", "iou3d": 0.0, "ious": [], "rejected": True}]
    summary = MethodResult(queries).summary()
    assert summary["by_kind"] == {"object": 0.5, "part": 0.0}
    assert summary["oracle_by_kind"] == {"object": 0.9, "part": 0.3} and abs(summary["oracle_miou"] - 0.7) < 1e-12
    assert "oracle_miou" not in MethodResult(queries[2:]).summary()
