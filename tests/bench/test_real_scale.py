from pairgs_ros.bench.real_scale import fast_over_full, real_scale_table
from pairgs_ros.params import STAGES


def _row(variant, seconds, cpu):
    per_stage = dict(zip(STAGES, seconds))
    return {"case": f"pairgs_{variant}_1M", "variant": variant, "device": "cpu", "seconds": per_stage,
            "total_s": sum(seconds), "cpu_seconds": dict(zip(STAGES, cpu)), "evaluations_per_view": 2e6,
            "nodes": 10, "peak_rss_gb": 1.0}


def test_fast_over_full_reports_total_stage_in_and_cpu_time():
    rows = [_row("full", [40, 5, 3, 1, 1], [60, 8, 5, 1, 1]), _row("fast", [5, 5, 3, 1, 1], [10, 8, 5, 1, 1])]
    ratios = fast_over_full(rows)
    assert ratios == {"total": 15 / 50, "IN": 5 / 40, "cpu": 25 / 75}
    table = real_scale_table({"results": rows})
    assert table.endswith("PairGS-Fast / PairGS: total 0.30, IN 0.12, cpu 0.33")
    assert fast_over_full(rows[:1]) == {} and "PairGS-Fast /" not in real_scale_table({"results": rows[:1]})
