"""What the benchmarks leave: one bar chart per group of cases and the markdown tables of the
README and docs/performance.md (``python -m pairgs_ros.bench report``)."""

from __future__ import annotations

import json
import os
from typing import Dict, List

from ..io.atomic import atomic_path
from .real_scale import real_scale_table


#: per group: the figure drawn as bars, and its unit
PLOTTED = {"ply": ("read_s", "s to read"), "raster": ("s_per_view", "s per view"),
           "pipeline": ("total_s", "s end to end"), "node": ("latency_p50_ms", "ms, query to cloud (p50)")}


def plot_group(path: str, title: str, group: str, rows: List[Dict]) -> None:
    """Bars: each case of ``group`` by its :data:`PLOTTED` figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, unit = PLOTTED[group]
    names = [row["case"] for row in rows]
    values = [row[key] for row in rows]
    fig, ax = plt.subplots(figsize=(8, 0.6 * len(rows) + 1.5))
    ax.barh(names, values, color="#3b7dd8")
    for y, (value, row) in enumerate(zip(values, rows)):
        extra = f"  {row['evaluations_per_s'] / 1e6:.0f} M eval/s" if "evaluations_per_s" in row else ""
        ax.text(value, y, f" {value:.3g}{extra}", va="center", fontsize=8)
    ax.set_xlabel(unit)
    ax.set_title(title, fontsize=9)
    ax.invert_yaxis()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def markdown(folder: str) -> str:
    """The README tables of every group measured into ``folder``."""
    out = []

    def load(group):
        path = os.path.join(folder, f"{group}.json")
        if not os.path.exists(path):
            return None
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)

    data = load("ply")
    if data:
        out += ["PLY I/O (1M Gaussians, SH degree 3, 248 MB, from the page cache):", "",
                "| case | write MB/s | read MB/s | peak RSS |", "|---|---|---|---|"]
        out += [f"| {r['case']} | {r['write_mb_s']:.0f} | {r['read_mb_s']:.0f} | {r['peak_rss_mb'] / 1024:.1f} GB |"
                for r in data["results"]]
        out.append("")
    data = load("raster")
    if data:
        out += ["Rasterization statistics (numba back end; splat-pixel evaluations = α computed for a footprint "
                "pixel not yet stopped; footprint pairs also count those skipped because their pixel had stopped):",
                "", "| case | s/view | M evaluations/s | M footprint pairs/s | total | peak RSS |",
                "|---|---|---|---|---|---|"]
        for r in data["results"]:
            total = f"{r['total_s']:.1f} s" if "total_s" in r else "—"
            pairs = f"{r['footprint_pairs_per_s'] / 1e6:.0f}" if "footprint_pairs_per_s" in r else "—"
            out.append(f"| {r['case']} | {r['s_per_view']:.3f} | {r['evaluations_per_s'] / 1e6:.0f} | {pairs} | "
                       f"{total} | {r['peak_rss_mb'] / 1024:.1f} GB |")
        out.append("")
    data = load("pipeline")
    if data:
        out += ["PairGS end to end (100 views at 320×240; seconds per stage as in the paper's runtime table):", "",
                "| case | IN | SP | PA | HC | SR | total | nodes | peak RSS |", "|---|---|---|---|---|---|---|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['case']} | {r['IN_s']:.1f} | {r['SP_s']:.1f} | {r['PA_s']:.1f} | {r['HC_s']:.2f} | "
                       f"{r['SR_s']:.1f} | {r['total_s']:.1f} | {r['nodes']} | {r['peak_rss_mb'] / 1024:.1f} GB |")
        for r in data["results"]:
            if "treedbscan_s" in r:
                out += ["", f"HC on the {r['gaussians'] // 1000}k graph ({r['edges']} edges): TreeDBSCAN "
                        f"{r['treedbscan_s']:.2f} s; DBSCAN once per threshold (10 runs): scikit-learn "
                        f"{r['sklearn_dbscan_x_levels_s']:.1f} s ({r['speedup_vs_sklearn']:.1f}× slower), this "
                        f"package's own single-level pass {r['own_dbscan_x_levels_s']:.2f} s "
                        f"({r['speedup_vs_own']:.1f}× slower)."]
        out.append("")
    data = load("real_scale")
    if data:
        scene = data["scene"]
        what = (f"{os.path.basename(scene['source'])} tiled {scene['copies']}×" if "source" in scene
                else "a generated scene of real size")
        out += [f"PairGS on {what} ({scene['size']:,} Gaussians, {scene['views']} views, masks "
                f"at {scene['width']}×{scene['height']}; seconds per stage):", "", real_scale_table(data), ""]
    data = load("node")
    if data:
        out += ["The node (300k Gaussians; 200 queries, each timed from publishing the query to receiving the "
                "target cloud in another process, text encoding included):", "",
                "| case | restart from cache to ready | p50 | p99 | max | mean points |", "|---|---|---|---|---|---|"]
        out += [f"| {r['case']} | {r['restart_to_ready_s']:.1f} s | {r['latency_p50_ms']:.0f} ms | "
                f"{r['latency_p99_ms']:.0f} ms | {r['latency_max_ms']:.0f} ms | {r['mean_points']:.0f} |"
                for r in data["results"]]
        out.append("")
    return "\n".join(out)
