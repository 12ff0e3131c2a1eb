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
