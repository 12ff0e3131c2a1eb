from types import SimpleNamespace

import numpy as np
import pytest

from pairgs_ros.eval.targets import summarize_targets, target_metrics


def _column_scene(opacities=None):
    """A 1 cm column of 101 truth Gaussians 1 mm apart along z (object 1), 20 table Gaussians
    (object 0) beside it, and one boundary-noise Gaussian; all opaque unless ``opacities``."""
    column = np.stack([np.zeros(101), np.zeros(101), np.linspace(0, 0.1, 101)], axis=1)
    table = np.stack([np.linspace(0.05, 0.07, 20), np.zeros(20), np.zeros(20)], axis=1)
    means = np.vstack([column, table, [[0.0, 0.02, 0.0]]]).astype(np.float32)
    obj = np.array([1] * 101 + [0] * 20 + [-1])
    query = {"text": "column", "kind": "object", "targets": [1]}
    opacities = np.full(len(means), 0.9) if opacities is None else opacities
    scene = SimpleNamespace(inputs=SimpleNamespace(scene=SimpleNamespace(means=means, opacities=opacities)), noise=obj < 0,
                            truth=lambda q: np.isin(obj, q["targets"]) & (obj >= 0))
    return scene, query


def test_the_truth_itself_scores_perfectly():
    scene, query = _column_scene()
    out = target_metrics(scene, query, np.arange(101))
    assert out["precision"] == out["target_iou3d"] == out["coverage"] == out["base_coverage"] == 1.0
    assert out["centroid_mm"] == pytest.approx(0.0, abs=1e-3)


def test_a_target_without_its_base_and_with_table_points():
    scene, query = _column_scene()
    # The top 60 mm of the column (z >= 40 mm) and 20 table points: the base (z <= 20 mm) is
    # beyond 5 mm of every target point, and 34 of the 81 published points are not the column's.
    target = np.concatenate([np.arange(40, 101), np.arange(101, 121)])
    out = target_metrics(scene, query, target)
    assert out["precision"] == pytest.approx(61 / 81)
    assert out["target_iou3d"] == pytest.approx(61 / 121)
    assert out["base_coverage"] == 0.0
    assert out["coverage"] == pytest.approx(66 / 101)  # z from 35 mm up: within 5 mm of z = 40 mm
    truth_centroid = np.array([0, 0, 0.05])
    published = scene.inputs.scene.means[target].mean(0)
    assert out["centroid_mm"] == pytest.approx(1000 * np.linalg.norm(published - truth_centroid), rel=1e-4)


def test_noise_counts_against_precision_but_not_in_the_iou():
    scene, query = _column_scene()
    out = target_metrics(scene, query, np.concatenate([np.arange(101), [121]]))
    assert out["precision"] == pytest.approx(101 / 102) and out["target_iou3d"] == 1.0


def test_near_transparent_gaussians_count_neither_for_nor_against_but_by_label_in_precision():
    opacities = np.full(122, 0.9)
    opacities[90:101] = 0.05  # the column's top 11: fuzz, no surface
    opacities[101:103] = 0.05  # two faint table Gaussians
    scene, query = _column_scene(opacities)
    without = target_metrics(scene, query, np.arange(90))
    assert without["target_iou3d"] == without["coverage"] == 1.0  # the faint top is not missed
    assert without["centroid_mm"] == pytest.approx(0.0, abs=1e-3)  # the surface's centroid, not 5.5 mm below
    faint = target_metrics(scene, query, np.arange(103))
    assert faint["target_iou3d"] == 1.0 and faint["precision"] == pytest.approx(101 / 103)
    assert target_metrics(scene, query, np.arange(121))["target_iou3d"] == pytest.approx(90 / 108)


def test_an_empty_target_has_no_precision_and_is_counted_empty():
    scene, query = _column_scene()
    empty = target_metrics(scene, query, np.zeros(0, np.int64))
    assert empty["precision"] is None and empty["centroid_mm"] is None and empty["coverage"] == 0.0
    full = target_metrics(scene, query, np.arange(101))
    per_query = [{"kind": "object", **empty}, {"kind": "object", **full}, {"kind": "plural", **full},
                 {"kind": "absent", "ious": []}]
    summary = summarize_targets(per_query)
    assert set(summary) == {"all", "object", "plural"}
    assert summary["object"]["precision"] == 1.0 and summary["object"]["empty"] == 0.5
    assert summary["object"]["coverage"] == 0.5 and summary["all"]["empty"] == pytest.approx(1 / 3)


def _two_columns():
    """Two 1 cm columns of 101 opaque Gaussians each, 5 cm apart (objects 1 and 2), named by one
    plural query."""
    z = np.linspace(0, 0.1, 101)
    means = np.vstack([np.stack([np.zeros(101), np.zeros(101), z], axis=1),
                       np.stack([np.full(101, 0.05), np.zeros(101), z], axis=1)]).astype(np.float32)
    obj = np.array([1] * 101 + [2] * 101)
    scene = SimpleNamespace(inputs=SimpleNamespace(scene=SimpleNamespace(means=means, opacities=np.full(202, 0.9))),
                            noise=np.zeros(202, bool), truth=lambda q: np.isin(obj, q["targets"]))
    return scene, {"text": "columns", "kind": "plural", "targets": [1, 2]}


def test_a_plural_answer_missing_one_instance_finds_half_of_them():
    scene, query = _two_columns()
    one = target_metrics(scene, query, np.arange(101))
    assert one["coverage"] == pytest.approx(0.5)
    assert one["instance_coverage"] == 0.0 and one["instances_found"] == 0.5
    # the second column's lowest 30 Gaussians (z to 29 mm) cover it to 34 mm (that one at 5 mm
    # exactly, either side in float32): about a third of it, under the floor
    part = target_metrics(scene, query, np.concatenate([np.arange(101), np.arange(101, 131)]))
    assert part["instance_coverage"] == pytest.approx(34.5 / 101, abs=0.6 / 101) and part["instances_found"] == 0.5
    both = target_metrics(scene, query, np.arange(202))
    assert both["instance_coverage"] == 1.0 and both["instances_found"] == 1.0
    empty = target_metrics(scene, query, np.zeros(0, np.int64))
    assert empty["instance_coverage"] == 0.0 and empty["instances_found"] == 0.0


def test_a_single_target_has_no_instance_figures_and_the_summary_averages_plurals_only():
    scene, query = _column_scene()
    single = target_metrics(scene, query, np.arange(101))
    assert single["instance_coverage"] is None and single["instances_found"] is None
    plural_scene, plural = _two_columns()
    half = target_metrics(plural_scene, plural, np.arange(101))
    summary = summarize_targets([{"kind": "object", **single}, {"kind": "plural", **half}])
    assert summary["all"]["instances_found"] == 0.5 and summary["object"]["instances_found"] is None
