"""``python -m pairgs_ros.bench real-scale`` and ``compare``: builds of real-scene size, stage by
stage, and device runs set beside the CPU figures.

The scene is a generated tabletop (``pairgs synth``: 1 M Gaussians, 150 views, masks at
960 × 720 by default), or with ``--gaussians FILE`` a real splat file tiled to ``--size``
(:mod:`.real_gaussians`); it is made once before the clock starts (a generated one is reused
with ``--scene DIR``), and each variant is built in its own process on ``--device``.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from typing import Dict, List, Sequence

import numpy as np

from ..io.atomic import atomic_path, atomic_write_text
from .runner import machine, run_isolated


def case_real_scale(scene_dir: str, variant: str, device: str) -> Dict:
    """One build of a generated scene, stage by stage (loading the files is not a stage).

    A build of a small part of the scene runs first, so that numba's compilation (cached on disk
    after the first run) is not timed.
    """
    import dataclasses

    from ..io.discovery import discover
    from ..params import STAGES, PairGSParams
    from ..pipeline import load_inputs, run_pipeline

    params = PairGSParams(variant=variant)
    inputs = load_inputs(discover(scene_dir), params.feature_level)
    part = np.sort(np.random.default_rng(0).choice(len(inputs.scene), min(len(inputs.scene), 20_000), replace=False))
    run_pipeline(dataclasses.replace(inputs, scene=inputs.scene.subset(part), cameras=inputs.cameras[:3],
                                     levels=inputs.levels[:3]), params, device=device, progress=False)
    # CPU time per stage (all threads): on a machine shared with other work it moves much less
    # than the wall time, which is what the stages are timed by.
    cpu_at = {}
    model = run_pipeline(inputs, params, device=device, progress=False,
                         on_stage=lambda stage: cpu_at.setdefault(stage, time.process_time()))
    cpu_at["end"] = time.process_time()
    seconds = {stage: model.timings[stage] for stage in STAGES}
    marks = [cpu_at[stage] for stage in STAGES] + [cpu_at["end"]]
    height, width = inputs.levels[0].mask_ids.shape
    return {"variant": variant, "device": str(model.info["device"]), "gaussians": len(inputs.scene),
            "views": len(inputs.cameras), "resolution": f"{width}x{height}", "seconds": seconds,
            "total_s": sum(seconds.values()), "cpu_seconds": dict(zip(STAGES, np.diff(marks).tolist())),
            # the completion graph, made after SR: not in total_s, its CPU time in SR's
            "completion_s": model.info["completion_s"],
            "nodes": len(model.tree), "edges": model.info["edges"], "evaluations": model.info["evaluations"],
            "evaluations_per_view": model.info["evaluations"] / len(inputs.cameras)}


#: real-scale defaults: the size of a medium LERF-OVS scene
REAL_SCALE = {"size": 1_000_000, "views": 150, "width": 960, "height": 720}


def size_label(size: int) -> str:
    """1000000 -> ``1M``, 2500000 -> ``2.5M``, 200000 -> ``200k``."""
    return f"{size / 1e6:g}M" if size >= 1_000_000 else f"{size // 1000}k"


def _real_scale_name(variant: str, size: int, views: int, width: int, height: int, source: str = None) -> str:
    real = f"{os.path.splitext(os.path.basename(source.rstrip(os.sep)))[0]}_" if source else ""
    return f"pairgs_{variant}_{real}{size_label(size)}_{views}views_{width}x{height}"


def _make_scene(folder: str, size, views: int, width: int, height: int, gaussians) -> Dict:
    """The scene to build (not timed): ``gaussians`` tiled, else a generated tabletop; what
    describes it, for the JSON."""
    if gaussians:
        print(f"tiling {gaussians} and segmenting its renders in {folder} (not timed) ...", flush=True)
        from .real_gaussians import write_timing_scene

        return write_timing_scene(folder, gaussians, size, views, width, height)
    from ..synthetic.options import SynthOptions
    from ..synthetic.tabletop import generate

    if not os.path.exists(os.path.join(folder, "cameras.json")):
        print(f"generating the scene in {folder} (not timed) ...", flush=True)
        generate(folder, options=SynthOptions(n_gaussians=size, train_views=views, eval_views=0, width=width,
                                              height=height), force=True)
    return {"generator": "pairgs synth", "seed": 0, "size": size, "views": views, "width": width, "height": height}


def real_scale(out: str, size, views: int, width: int, height: int, device: str = "cpu",
               scene: str = None, variants=("full", "fast"), gaussians: str = None) -> Dict:
    """Make (or reuse) the scene, build it once per variant in its own process, write
    ``out/real_scale.json`` and ``.png``; returns what was written. ``gaussians``: a splat file
    tiled to ``size`` (None: as it is) instead of a generated scene of ``size``."""
    import shutil

    os.makedirs(out, exist_ok=True)
    where = machine()
    print(f"machine: {where}")
    folder = scene or tempfile.mkdtemp(prefix="pairgs-real-scale-")
    try:
        described = _make_scene(folder, size, views, width, height, gaussians)
        rows = []
        for variant in variants:
            extra = ["--scene", folder, "--variant", variant, "--device", device]
            result = {"case": _real_scale_name(variant, described["size"], views, width, height, gaussians),
                      **run_isolated("real-scale", extra)}
            rows.append(result)
            print(json.dumps(result), flush=True)
    finally:
        if scene is None:
            shutil.rmtree(folder, ignore_errors=True)
    data = {"machine": where, "scene": described, "results": rows, "fast_over_full": fast_over_full(rows)}
    atomic_write_text(os.path.join(out, "real_scale.json"), json.dumps(data, indent=1))
    _plot_stages(os.path.join(out, "real_scale.png"), f"real-scale builds\n{where}", rows)
    print(real_scale_table(data))
    return data


def fast_over_full(rows: List[Dict]) -> Dict:
    """PairGS-Fast's time over PairGS's, in total, stage IN and CPU time, from the first build
    of each variant; empty without both."""
    by_variant = {}
    for r in rows:
        by_variant.setdefault(r["variant"], r)
    if not {"full", "fast"} <= set(by_variant):
        return {}
    fast, full = by_variant["fast"], by_variant["full"]
    ratios = {"total": fast["total_s"] / full["total_s"], "IN": fast["seconds"]["IN"] / full["seconds"]["IN"]}
    if "cpu_seconds" in fast and "cpu_seconds" in full:
        ratios["cpu"] = sum(fast["cpu_seconds"].values()) / sum(full["cpu_seconds"].values())
    return ratios


def real_scale_table(data: Dict) -> str:
    """The markdown table of a real_scale.json, and Fast's time over full's when it has both."""
    from ..params import STAGES

    lines = ["| case | device | " + " | ".join(STAGES) + " | total | CPU time | M evaluations/view | nodes | peak RSS |",
             "|---|---|" + "---|" * len(STAGES) + "---|---|---|---|---|"]
    for r in data["results"]:
        cpu = f"{sum(r['cpu_seconds'].values()):.0f} s" if "cpu_seconds" in r else "—"
        per_view = f"{r['evaluations_per_view'] / 1e6:.0f}" if "evaluations_per_view" in r else "—"
        lines.append(f"| {r['case']} | {r['device']} | " + " | ".join(f"{r['seconds'][s]:.1f}" for s in STAGES)
                     + f" | {r['total_s']:.1f} s | {cpu} | {per_view} | {r['nodes']} | {r['peak_rss_gb']:.1f} GB |")
    ratios = fast_over_full(data["results"])
    if ratios:
        lines += ["", "PairGS-Fast / PairGS: " + ", ".join(f"{name} {value:.2f}" for name, value in ratios.items())]
    return "\n".join(lines)


def compare_table(folder: str, baselines: Sequence[str]) -> str:
    """Markdown: every real_scale.json under ``folder`` (e.g. device runs), each case beside the
    same case of the ``baselines`` files (e.g. the CPU figures in docs/bench), stage by stage."""
    from ..params import STAGES

    def load(path):
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)

    reference = {}
    for baseline in baselines:
        if os.path.exists(baseline):
            base = load(baseline)
            reference.update({r["case"]: (r, base["machine"]) for r in base["results"]})
    lines = ["| case | machine | " + " | ".join(STAGES) + " | total | peak RSS |",
             "|---|---|" + "---|" * len(STAGES) + "---|---|"]
    found = sorted(os.path.join(root, name) for root, _, names in os.walk(folder) for name in names
                   if name == "real_scale.json")
    for path in found:
        data = load(path)
        for r in data["results"]:
            rows = [(r, f"{data['machine']} ({r['device']})")]
            if r["case"] in reference:
                base_row, base_machine = reference[r["case"]]
                rows.append((base_row, f"{base_machine} ({base_row['device']})"))
            for row, where in rows:
                lines.append(f"| {r['case']} | {where} | " + " | ".join(f"{row['seconds'][s]:.1f}" for s in STAGES)
                             + f" | {row['total_s']:.1f} s | {row['peak_rss_gb']:.1f} GB |")
            if r["case"] not in reference:
                lines.append(f"| {r['case']} | {', '.join(baselines)}: no such case | " + " | ".join("—" for _ in STAGES)
                             + " | — | — |")
    if not found:
        lines.append(f"| no real_scale.json under {folder} | | " + " | ".join("" for _ in STAGES) + " | | |")
    return "\n".join(lines)


def _plot_stages(path: str, title: str, rows: List[Dict]) -> None:
    """Stacked bars: where each build's time goes, stage by stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..params import STAGES

    fig, ax = plt.subplots(figsize=(9, 0.7 * len(rows) + 2.2))
    left = np.zeros(len(rows))
    for stage, color in zip(STAGES, ("#3b7dd8", "#e08a2e", "#5aa05a", "#c44e52", "#8172b2")):
        values = np.array([r["seconds"][stage] for r in rows])
        ax.barh([r["case"] for r in rows], values, left=left, color=color, label=stage)
        left += values
    for y, r in enumerate(rows):
        ax.text(left[y], y, f" {r['total_s']:.0f} s, {r['peak_rss_gb']:.1f} GB", va="center", fontsize=8)
    ax.set_xlabel("seconds")
    ax.set_title(title, fontsize=9)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.25 * left.max())
    ax.legend(ncol=len(STAGES), fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.35))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
