from pairgs_ros.eval.report import write_report
from pairgs_ros.eval.scoring import MethodResult


def _query(text, iou3d, oracle, rank=0):
    return {"scene": "s", "text": text, "kind": "object", "iou3d": iou3d, "ious": [iou3d], "rejected": False,
            "oracle_iou3d": oracle, "oracle_rank": rank}


def test_the_oracle_verdict_says_whether_the_tree_or_the_selection_missed(tmp_path):
    pairgs = MethodResult([_query("mug", 0.80, 0.85), _query("strap", 0.05, 0.3, rank=40),
                           _query("duck head", 0.4, 0.7, rank=4), {"scene": "s", "text": "a spoon", "kind": "absent",
                                                                   "iou3d": 0.0, "ious": [], "rejected": True}],
                          seconds=[2.0], feature_dim=384)
    baseline = MethodResult([dict(_query("mug", 0.6, 0.0)), dict(_query("strap", 0.1, 0.0))], seconds=[1.0],
                            feature_dim=384, extra={"scenes": [{"scene": "s", "threshold": 0.5}]})
    report = {"methods": {"pairgs": pairgs.summary(), "lang-per-gaussian": baseline.summary()}, "scenes": ["/x/s"],
              "absent_rule": ["cosine", 0.46], "raw_absent_rule": ["relevancy", 0.4]}
    write_report(report, str(tmp_path))
    text = (tmp_path / "report.md").read_text()
    rows = {}  # the first row naming each method or query
    for line in text.splitlines():
        if line.endswith("|"):
            rows.setdefault(line.split(" | ")[0].lstrip("| "), line)
    assert rows["mug"].endswith("| found |")
    assert rows["strap"].endswith("| tree lacks the node |") and "| 40 |" in rows["strap"]
    assert rows["duck head"].endswith("| selection misses it |")
    assert "cosine ≥ 0.46 (no-centring: relevancy ≥ 0.4 on the features as built;" in text and "thresholds chosen by the sweep per scene: 0.5" in text
    assert rows["pairgs"].startswith("| pairgs | 0.417") and "| 1.00 |" in rows["pairgs"]  # the spoon rejected
    assert (tmp_path / "miou.png").stat().st_size > 1000


def test_the_target_table_shows_a_plural_worst_instance_and_blank_cells_where_a_kind_has_none(tmp_path):
    summary = MethodResult([_query("mug", 0.8, 0.85)], seconds=[1.0], feature_dim=384).summary()
    row = {"precision": 0.95, "target_iou3d": 0.9, "coverage": 0.9, "base_coverage": 0.95, "centroid_mm": 2.5,
           "instance_coverage": None, "instances_found": None, "empty": 0.0}
    summary["targets"] = {"object": row, "plural": {**row, "instance_coverage": 0.31, "instances_found": 0.5}}
    write_report({"methods": {"pairgs": summary}, "scenes": ["/x/s"]}, str(tmp_path))
    lines = (tmp_path / "report.md").read_text().splitlines()
    assert "| pairgs | object | 0.95 | 0.90 | 0.90 | 0.95 | 2.5 | — | — | 0.00 |" in lines
    assert "| pairgs | plural | 0.95 | 0.90 | 0.90 | 0.95 | 2.5 | 0.31 | 0.50 | 0.00 |" in lines
