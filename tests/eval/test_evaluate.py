import json

import pytest

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.eval.evaluate import METHODS, evaluate
from pairgs_ros.eval.suites import suite_scenes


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
        targets = method["targets"]
        assert {"all", "object", "plural"} <= set(targets)
        assert set(targets["all"]) == {"precision", "target_iou3d", "coverage", "base_coverage", "centroid_mm",
                                       "instance_coverage", "instances_found", "empty"}
        assert 0 <= targets["plural"]["instances_found"] <= 1 and targets["object"]["instances_found"] is None
        present = [q for q in method["per_query"] if q["kind"] != "absent"]
        assert all("target_iou3d" in q and "base_coverage" in q for q in present)
    truth = written["truth_render"]
    assert {"object", "part", "plural"} <= set(truth["by_kind"]) and 0.5 < truth["miou"] <= 1
    assert len(truth["per_query"]) == sum(1 for q in written["methods"]["pairgs"]["per_query"] if q["kind"] != "absent")
    assert set(written["methods"]["pairgs"]["oracle_by_kind"]) == set(truth["by_kind"])
    assert "oracle_miou" not in written["methods"]["lang-per-gaussian"]
    pairgs = written["methods"]["pairgs"]["targets"]["object"]
    assert pairgs["precision"] > 0.5 and 0 < pairgs["coverage"] <= 1  # the ci scene is too sparse for more
    text = (tmp_path / "out" / "report.md").read_text()
    assert "## Methods" in text and "## Ablations" in text and "emulated SAM" in text
    assert "| *ground truth's own render* |" in text and "| *pairgs's oracle node, rendered* |" in text
    assert "## Target clouds (as published)" in text and "| lang-per-gaussian | object |" in text
    for png in ("miou.png", "gallery.png", "targets.png"):
        assert (tmp_path / "out" / png).stat().st_size > 1000


def test_bad_input(tmp_path, ci_scene, capsys):
    with pytest.raises(PairGSError, match="unknown method"):
        evaluate([ci_scene], tmp_path / "x", methods=["magic"])
    assert main(["eval", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no gt/ folder" in capsys.readouterr().err


def test_quality_regression_on_a_mid_size_scene(tmp_path_factory, minilm):
    # The `regression` suite's scene is deterministic; its figures are in docs/eval/suites.md. The
    # bounds leave room for floating-point differences between machines, not for a method that got
    # worse.
    scenes = suite_scenes("regression", str(tmp_path_factory.mktemp("regression")), minilm)
    report = evaluate(scenes, tmp_path_factory.mktemp("out"), methods=["pairgs", "lang-per-gaussian"],
                      encoder=minilm, progress=False, gallery=False)
    pairgs, baseline = report["methods"]["pairgs"], report["methods"]["lang-per-gaussian"]
    assert pairgs["miou"] - baseline["miou"] >= 0.05, (pairgs["miou"], baseline["miou"])
    assert pairgs["by_kind"]["object"] >= 0.78
    # the centred cosine floor serves CLIP's cosine scale too; on these caption-embedding features it
    # rejects 0.40 of the absent objects, the near ones pass (docs/eval/suites.md, "The regression check")
    assert pairgs["absent_rejection"] >= 0.25 and pairgs["present_false_rejection"] <= 0.03
