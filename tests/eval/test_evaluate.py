import json

import numpy as np
import pytest

from pairgs_ros.eval.evaluate import (
    METHODS,
    evaluate,
    load_benchmark,
    score_selection,
    suite_scenes,
)
from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.raster import prepare


@pytest.fixture(scope="module")
def ci_scene(tmp_path_factory, minilm):
    return suite_scenes("ci", str(tmp_path_factory.mktemp("suite")), minilm)[0]


def test_scoring_the_truth_and_nothing(ci_scene):
    scene = load_benchmark(ci_scene)
    prepared = prepare(scene.inputs.scene, "cpu")
    query = next(q for q in scene.queries if q["kind"] == "object" and q["text"] == "mug")
    truth = np.nonzero(scene.truth(query))[0]
    perfect = score_selection(scene, query, truth, prepared)
    assert perfect["iou3d"] == 1.0 and perfect["ious"] and min(perfect["ious"]) > 0.6
    empty = score_selection(scene, query, np.zeros(0, np.int64), prepared)
    assert empty["iou3d"] == 0.0 and max(empty["ious"]) == 0.0


def test_ci_suite_end_to_end(ci_scene, tmp_path, minilm):
    report = evaluate([ci_scene], tmp_path / "out", encoder=minilm, progress=False)
    assert set(report["methods"]) == set(METHODS)
    written = json.loads((tmp_path / "out" / "results.json").read_text())
    with open(f"{ci_scene}/queries.json") as handle:
        n_queries = len(json.load(handle))
    for name, method in written["methods"].items():
        assert {"miou", "macc25", "macc50", "iou3d", "seconds", "per_query"} <= set(method)
        assert 0 <= method["miou"] <= 1 and method["macc50"] <= method["macc25"]
        assert len(method["per_query"]) == n_queries
    text = (tmp_path / "out" / "report.md").read_text()
    assert "## Methods" in text and "## Ablations" in text and "emulated SAM" in text
    for png in ("miou.png", "gallery.png"):
        assert (tmp_path / "out" / png).stat().st_size > 1000


def test_bad_input(tmp_path, ci_scene, capsys):
    with pytest.raises(PairGSError, match="no gt/ folder"):
        load_benchmark(tmp_path)
    with pytest.raises(PairGSError, match="unknown method"):
        evaluate([ci_scene], tmp_path / "x", methods=["magic"])
    assert main(["eval", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no gt/ folder" in capsys.readouterr().err


def test_lang_per_gaussian_picks_the_best_threshold_of_its_sweep():
    from types import SimpleNamespace

    from pairgs_ros.eval.evaluate import _lang_per_gaussian

    # Gaussians 0..9 are the truth; their cosine with the query is 0.62, the rest's 0.41 (and
    # two distractors at 0.58): only thresholds in (0.58, 0.62] select exactly the truth.
    truth = np.zeros(40, bool)
    truth[:10] = True
    cosine = np.where(truth, 0.62, 0.41)
    cosine[20:22] = 0.58
    features = np.stack([cosine, np.sqrt(1 - cosine ** 2)], axis=1).astype(np.float32)
    scene = SimpleNamespace(queries=[{"text": "thing", "kind": "object", "targets": [1]}], truth=lambda query: truth,
                            noise=np.zeros(40, bool))
    encoder = SimpleNamespace(encode=lambda texts: np.array([[1.0, 0.0]], np.float32))
    answer = _lang_per_gaussian(scene, encoder, features, 0.0)
    assert 0.58 < answer.extra["threshold"] <= 0.62
    assert answer.indices[0].tolist() == list(range(10)) and answer.feature_dim == 2


def test_quality_regression_on_a_mid_size_scene(tmp_path_factory, minilm):
    # The `regression` suite's scene (100k Gaussians, 60 views, seed 5) is deterministic. Measured
    # when this test was written: pairgs mIoU 0.619, lang-per-gaussian (full dimension) 0.550,
    # pairgs absent rejection 0.90 and present false rejection 0.045; the bounds leave room for
    # floating-point differences between machines, not for a method that got worse.
    scenes = suite_scenes("regression", str(tmp_path_factory.mktemp("regression")), minilm)
    report = evaluate(scenes, tmp_path_factory.mktemp("out"), methods=["pairgs", "lang-per-gaussian"],
                      encoder=minilm, progress=False, gallery=False)
    pairgs, baseline = report["methods"]["pairgs"], report["methods"]["lang-per-gaussian"]
    assert pairgs["miou"] - baseline["miou"] >= 0.05, (pairgs["miou"], baseline["miou"])
    assert pairgs["by_kind"]["object"] >= 0.78
    assert pairgs["absent_rejection"] >= 0.8 and pairgs["present_false_rejection"] <= 0.1
