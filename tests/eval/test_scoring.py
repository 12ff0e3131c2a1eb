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
