"""Benchmarks (scripts, not tests): ``python -m pairgs_ros.bench {ply,raster,pipeline,node,real-scale,all} [--out DIR]``.

Each case runs in its own process so that its peak RSS is its own. Results are printed as a
table, written to ``DIR/<name>.json`` and drawn as ``DIR/<name>.png``.

``real-scale`` builds a generated tabletop of real-scene size (``pairgs synth``: 1 M Gaussians,
150 views, masks at 960 × 720 by default), full PairGS and PairGS-Fast, on ``--device``; the
scene is generated once before the clock starts (or reused with ``--scene DIR``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, List

import numpy as np


def machine() -> str:
    """One line naming the machine the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import numba
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu}, {os.cpu_count()} cores, numba {numba.get_num_threads()} threads "
            f"(OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}), {gpu}")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --------------------------------------------------------------------------- cases


def _case_ply(n: int) -> Dict:
    from ..io.scene import GaussianScene, read_ply, write_ply

    rng = np.random.default_rng(0)
    scene = GaussianScene(means=rng.normal(size=(n, 3)), quats=np.tile([1.0, 0, 0, 0], (n, 1)),
                          log_scales=rng.normal(-4, 0.5, (n, 3)), opacity_logits=rng.normal(size=n),
                          sh=rng.normal(size=(n, 16, 3)), normals=np.zeros((n, 3)))
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "bench.ply")
        started = time.perf_counter()
        write_ply(scene, path)
        write_s = time.perf_counter() - started
        size_mb = os.path.getsize(path) / 1e6
        os.system(f"cat {path} > /dev/null")  # read speed from the page cache, not the disk
        started = time.perf_counter()
        again = read_ply(path)
        read_s = time.perf_counter() - started
    assert len(again) == n
    return {"gaussians": n, "file_mb": size_mb, "write_s": write_s, "read_s": read_s,
            "write_mb_s": size_mb / write_s, "read_mb_s": size_mb / read_s}


def _toy(n: int, views: int, width: int, height: int):
    from ..synthetic.toy import make_toy_scene

    return make_toy_scene(n_gaussians=n, n_views=views, width=width, height=height, seed=0)


def _case_raster(n: int, width: int, height: int, views: int = 12) -> Dict:
    from ..raster import prepare
    from ..raster.stats import composite

    toy = _toy(n, views, width, height)
    prepared = prepare(toy.scene, "cpu")
    composite(prepared, toy.cameras[0])  # JIT warm-up (numba caches compiled code on disk)
    seconds, evaluations, pairs = [], 0, 0
    for camera in toy.cameras[1:]:
        started = time.perf_counter()
        out = composite(prepared, camera)
        seconds.append(time.perf_counter() - started)
        evaluations += out.evaluations
        pairs += out.footprint_pairs
    total = float(np.sum(seconds))
    return {"gaussians": n, "resolution": f"{width}x{height}", "views": len(seconds),
            "s_per_view": float(np.median(seconds)), "evaluations_per_s": evaluations / total,
            "footprint_pairs_per_s": pairs / total, "evaluations_per_view": evaluations / len(seconds)}


def _case_lifting(n: int, width: int, height: int, views: int, lift: str) -> Dict:
    from ..raster import ViewInput, gather_views, prepare, view_stats

    toy = _toy(n, views, width, height)
    prepared = prepare(toy.scene, "cpu")
    rng = np.random.default_rng(1)
    table = rng.normal(size=(len(toy.names), 6)).astype(np.float32)
    inputs = []
    for camera in toy.cameras:  # masks from the true labels, made before the clock starts
        ids = view_stats(prepared, camera).id_map
        inputs.append(ViewInput(camera, np.where(ids >= 0, toy.labels[np.maximum(ids, 0)], -1).astype(np.int16),
                                table))
    started = time.perf_counter()
    stats = gather_views(prepared, inputs, lift=lift, progress=False)
    total = time.perf_counter() - started
    return {"gaussians": n, "resolution": f"{width}x{height}", "views": views, "lift": lift,
            "total_s": total, "s_per_view": total / views, "evaluations_per_s": stats.evaluations / total}


def _toy_scene_dir(n: int, views: int, width: int, height: int) -> str:
    """A generated toy scene with language features in a temporary folder (made before timing)."""
    from ..encoders import make_encoder
    from ..synthetic.toy import write_toy_scene

    folder = tempfile.mkdtemp(prefix="pairgs-bench-")
    write_toy_scene(_toy(n, views, width, height), folder, encoder=make_encoder("minilm"))
    return folder


def _sklearn_dbscan_levels(edges, weights, n: int, params) -> float:
    """Seconds for scikit-learn's DBSCAN once per threshold on the same graph (precomputed sparse
    distances 1 − e; min_samples k + 1 because scikit-learn counts the point itself)."""
    from scipy.sparse import csr_matrix
    from sklearn.cluster import DBSCAN

    distance = csr_matrix((np.maximum(1.0 - weights, 1e-9), (edges.src, edges.dst)), shape=(n, n))
    started = time.perf_counter()
    for theta in params.thresholds:
        DBSCAN(eps=1.0 - theta, min_samples=params.k + 1, metric="precomputed").fit(distance)
    return time.perf_counter() - started


def _case_pipeline(n: int, variant: str, views: int = 100, width: int = 320, height: int = 240,
                   compare_dbscan: bool = False) -> Dict:
    import shutil

    from ..io.discovery import discover
    from ..params import STAGES, PairGSParams
    from ..pipeline import lift, load_inputs, run_pipeline
    from ..tree import single_level_dbscan, tree_dbscan

    folder = _toy_scene_dir(n, views, width, height)
    try:
        params = PairGSParams(variant=variant)
        inputs = load_inputs(discover(folder), params.feature_level)
        lifted = lift(inputs, params, device="cpu", progress=False)  # timed; reported as IN
        model = run_pipeline(inputs, params, device="cpu", progress=False, lifted=lifted)
        result = {"gaussians": n, "views": views, "resolution": f"{width}x{height}", "variant": variant,
                  **{f"{stage}_s": model.timings[stage] for stage in STAGES},
                  "total_s": sum(model.timings.values()), "nodes": len(model.tree), "edges": model.info["edges"]}
        if compare_dbscan:
            # HC against DBSCAN run once per threshold on the whole graph, on the same edges.
            from ..pipeline import _stage_pa, _stage_sp

            _, edges = _stage_sp(inputs, lifted.stats, params, "cpu")
            weights, _ = _stage_pa(lifted.stats, edges, params, "cpu")
            started = time.perf_counter()
            tree_dbscan(edges.src, edges.dst, weights, n, k=params.k, thresholds=params.thresholds,
                        rho_min=params.rho_min)
            tree_s = time.perf_counter() - started
            started = time.perf_counter()
            for theta in params.thresholds:
                single_level_dbscan(edges.src, edges.dst, weights, n, k=params.k, theta=theta)
            repeated_s = time.perf_counter() - started
            sklearn_s = _sklearn_dbscan_levels(edges, weights, n, params)
            result.update({"treedbscan_s": tree_s, "own_dbscan_x_levels_s": repeated_s,
                           "sklearn_dbscan_x_levels_s": sklearn_s, "speedup_vs_own": repeated_s / tree_s,
                           "speedup_vs_sklearn": sklearn_s / tree_s})
        return result
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _case_node(n: int = 300_000, queries: int = 200) -> Dict:
    """Restart from cache to ready, query → target cloud latency in another process, and Ctrl-C
    to exit."""
    import random
    import shutil
    import signal

    from ..pipeline import build
    from ..ros.client import QueryClient

    folder = _toy_scene_dir(n, 40, 320, 240)
    try:
        build(folder, progress=False)  # the cache the node restarts from
        domain = random.randint(100, 200)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        client = QueryClient(domain_id=domain)
        started = time.perf_counter()
        node = subprocess.Popen([sys.executable, "-m", "pairgs_ros.ros.node", "--ros-args", "-p", f"scene_dir:={folder}"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            client.wait_ready(300)
            restart_s = time.perf_counter() - started
            texts = ["red ball", "green mug", "mug handle", "a blue cube", "a book", "the table", "red balls",
                     "a small sphere", "a green cup", "something to read"]
            latencies, points = [], []
            for i in range(queries):
                last, cloud, latency = client.ask(texts[i % len(texts)])
                latencies.append(latency)
                points.append(len(cloud))
        finally:
            client.close()
            stopped = time.perf_counter()
            node.send_signal(signal.SIGINT)
            node.wait(timeout=30)
            exit_s = time.perf_counter() - stopped
        ms = 1000 * np.asarray(latencies)
        return {"gaussians": n, "queries": queries, "restart_to_ready_s": restart_s, "sigint_to_exit_s": exit_s,
                "latency_p50_ms": float(np.percentile(ms, 50)), "latency_p99_ms": float(np.percentile(ms, 99)),
                "latency_max_ms": float(ms.max()), "mean_points": float(np.mean(points))}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _case_real_scale(scene_dir: str, variant: str, device: str) -> Dict:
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
            "nodes": len(model.tree), "edges": model.info["edges"], "evaluations": model.info["evaluations"]}


#: real-scale defaults: the size of a medium LERF-OVS scene
REAL_SCALE = {"size": 1_000_000, "views": 150, "width": 960, "height": 720}


def _real_scale_name(variant: str, size: int, views: int, width: int, height: int) -> str:
    count = f"{size / 1e6:g}M" if size >= 1_000_000 else f"{size // 1000}k"
    return f"pairgs_{variant}_{count}_{views}views_{width}x{height}"


def real_scale(out: str, size: int, views: int, width: int, height: int, device: str = "cpu",
               scene: str = None, variants=("full", "fast")) -> Dict:
    """Generate (or reuse) the scene, build it once per variant in its own process, write
    ``out/real_scale.json`` and ``.png``; returns what was written."""
    import shutil

    from ..synthetic.tabletop import SynthOptions, generate

    os.makedirs(out, exist_ok=True)
    where = machine()
    print(f"machine: {where}")
    folder = scene or tempfile.mkdtemp(prefix="pairgs-real-scale-")
    try:
        if not os.path.exists(os.path.join(folder, "cameras.json")):
            print(f"generating the scene in {folder} (not timed) ...", flush=True)
            generate(folder, options=SynthOptions(n_gaussians=size, train_views=views, eval_views=0, width=width,
                                                  height=height), force=True)
        rows = []
        for variant in variants:
            extra = ["--scene", folder, "--variant", variant, "--device", device]
            result = {"case": _real_scale_name(variant, size, views, width, height),
                      **_run_isolated("real-scale", extra)}
            rows.append(result)
            print(json.dumps(result), flush=True)
    finally:
        if scene is None:
            shutil.rmtree(folder, ignore_errors=True)
    data = {"machine": where, "scene": {"generator": "pairgs synth", "seed": 0, "size": size, "views": views,
                                        "width": width, "height": height}, "results": rows}
    with open(os.path.join(out, "real_scale.json"), "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=1)
    _plot_stages(os.path.join(out, "real_scale.png"), f"real-scale builds\n{where}", rows)
    print(real_scale_table(data))
    return data


def real_scale_table(data: Dict) -> str:
    """The markdown table of a real_scale.json."""
    from ..params import STAGES

    lines = ["| case | device | " + " | ".join(STAGES) + " | total | CPU time | nodes | peak RSS |",
             "|---|---|" + "---|" * len(STAGES) + "---|---|---|---|"]
    for r in data["results"]:
        cpu = f"{sum(r['cpu_seconds'].values()):.0f} s" if "cpu_seconds" in r else "—"
        lines.append(f"| {r['case']} | {r['device']} | " + " | ".join(f"{r['seconds'][s]:.1f}" for s in STAGES)
                     + f" | {r['total_s']:.1f} s | {cpu} | {r['nodes']} | {r['peak_rss_gb']:.1f} GB |")
    return "\n".join(lines)


def compare_table(folder: str, baseline: str) -> str:
    """Markdown: every real_scale.json under ``folder`` (e.g. device runs), each case beside the
    same case of ``baseline`` (e.g. the CPU figures in docs/bench), stage by stage."""
    from ..params import STAGES

    def load(path):
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)

    reference = {}
    if os.path.exists(baseline):
        base = load(baseline)
        reference = {r["case"]: (r, base["machine"]) for r in base["results"]}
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
                lines.append(f"| {r['case']} | {baseline}: no such case | " + " | ".join("—" for _ in STAGES)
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
    fig.savefig(path, dpi=110)
    plt.close(fig)


CASES: Dict[str, Dict[str, Callable[[], Dict]]] = {
    "ply": {
        "ply_1M_sh3": lambda: _case_ply(1_000_000),
    },
    "raster": {
        "raster_300k_320x240": lambda: _case_raster(300_000, 320, 240),
        "raster_300k_640x480": lambda: _case_raster(300_000, 640, 480),
        "raster_1M_320x240": lambda: _case_raster(1_000_000, 320, 240),
        "lift_full_300k_100views": lambda: _case_lifting(300_000, 320, 240, 100, "full"),
        "lift_fast_300k_100views": lambda: _case_lifting(300_000, 320, 240, 100, "fast"),
    },
    "pipeline": {
        "pairgs_full_300k_100views": lambda: _case_pipeline(300_000, "full", compare_dbscan=True),
        "pairgs_fast_300k_100views": lambda: _case_pipeline(300_000, "fast"),
        "pairgs_full_1M_100views": lambda: _case_pipeline(1_000_000, "full"),
        "pairgs_full_2.5M_100views": lambda: _case_pipeline(2_500_000, "full"),
    },
    "node": {
        "node_300k_200queries": lambda: _case_node(300_000, 200),
    },
}


def _run_case(name: str, args) -> Dict:
    if name == "real-scale":
        result = _case_real_scale(args.scene, args.variant, args.device)
        result["peak_rss_gb"] = peak_rss_mb() / 1024
        return result
    for group in CASES.values():
        if name in group:
            result = group[name]()
            result["peak_rss_mb"] = peak_rss_mb()
            return result
    raise SystemExit(f"error: unknown case {name!r}")


def _run_isolated(name: str, extra=()) -> Dict:
    output = subprocess.run([sys.executable, "-m", "pairgs_ros.bench", "--case", name, *extra],
                            check=True, capture_output=True, text=True).stdout
    return json.loads(output.strip().splitlines()[-1])


#: per group: the figure drawn as bars, and its unit
PLOTTED = {"ply": ("read_s", "s to read"), "raster": ("s_per_view", "s per view"),
           "pipeline": ("total_s", "s end to end"), "node": ("latency_p50_ms", "ms, query to cloud (p50)")}


def _plot(path: str, title: str, group: str, rows: List[Dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.atomic import atomic_path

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
        out += [f"PairGS on a generated scene of real size ({scene['size']:,} Gaussians, {scene['views']} views, masks "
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


def main(argv=None) -> int:
    # Idle OpenMP threads sleep instead of spinning: on a machine shared with other work a
    # spinning thread takes the CPU its busy sibling needs (3-4x slower views measured on a
    # loaded 2-core machine); set before numba's and torch's OpenMP runtimes start.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    parser = argparse.ArgumentParser(prog="python -m pairgs_ros.bench", description=__doc__)
    parser.add_argument("group", nargs="?", choices=sorted(CASES) + ["real-scale", "all", "report", "compare"],
                        default="all", help="a group of cases, all of them, 'report' (markdown tables of what --out "
                        "holds) or 'compare' (real-scale runs under --out beside --baseline)")
    parser.add_argument("--baseline", default=os.path.join("docs", "bench", "real_scale.json"),
                        help="compare: the real_scale.json to put beside the runs")
    parser.add_argument("--out", default="bench_out", help="folder for JSON and PNG results")
    scale = parser.add_argument_group("real-scale")
    for name, value in REAL_SCALE.items():
        scale.add_argument(f"--{name}", type=int, default=value)
    scale.add_argument("--device", default="cpu", help="cpu or cuda")
    scale.add_argument("--scene", help="a generated scene folder to reuse (generated there when missing)")
    scale.add_argument("--variant", choices=("full", "fast"), action="append",
                       help="only this variant (repeatable; default both)")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # internal: run one case, print JSON
    args = parser.parse_args(argv)
    if args.case:
        if args.variant:
            args.variant = args.variant[0]
        print(json.dumps(_run_case(args.case, args)))
        return 0
    if args.group == "report":
        print(markdown(args.out))
        return 0
    if args.group == "compare":
        print(compare_table(args.out, args.baseline))
        return 0
    if args.group in ("real-scale", "all"):
        real_scale(args.out, args.size, args.views, args.width, args.height, device=args.device, scene=args.scene,
                   variants=tuple(args.variant or ("full", "fast")))
        if args.group == "real-scale":
            return 0
    groups = sorted(CASES) if args.group == "all" else [args.group]
    os.makedirs(args.out, exist_ok=True)
    where = machine()
    print(f"machine: {where}")
    for group in groups:
        rows = []
        for name in CASES[group]:
            result = {"case": name, **_run_isolated(name)}
            rows.append(result)
            print(json.dumps(result))
        with open(os.path.join(args.out, f"{group}.json"), "w", encoding="utf-8") as handle:
            json.dump({"machine": where, "results": rows}, handle, indent=1)
        _plot(os.path.join(args.out, f"{group}.png"), f"{group} — {where}", group, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
