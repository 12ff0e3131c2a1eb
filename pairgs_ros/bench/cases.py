"""The benchmark cases on generated toy scenes, grouped as ``python -m pairgs_ros.bench`` runs them.

``ply``: writing and reading an INRIA PLY; ``raster``: the rasterizer's statistics pass and the
lifting over many views; ``pipeline``: PairGS end to end, stage by stage, with TreeDBSCAN beside
DBSCAN run once per threshold; ``node``: a restart from the cache and query-to-cloud latency
seen from another process. Each case returns its figures as a dict (:data:`CASES`); every
scene is made before the clock starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict

import numpy as np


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


def time_views(prepared, cameras) -> Dict:
    """Composite ``cameras`` one by one, the first a warm-up (numba caches compiled code on
    disk): seconds per view (median), evaluations and footprint pairs per second and per view."""
    from ..raster.stats import composite

    composite(prepared, cameras[0])
    seconds, evaluations, pairs = [], 0, 0
    for camera in cameras[1:]:
        started = time.perf_counter()
        out = composite(prepared, camera)
        seconds.append(time.perf_counter() - started)
        evaluations += out.evaluations
        pairs += out.footprint_pairs
    total = float(np.sum(seconds))
    return {"resolution": f"{cameras[0].width}x{cameras[0].height}", "views": len(seconds),
            "s_per_view": float(np.median(seconds)), "evaluations_per_s": evaluations / total,
            "footprint_pairs_per_s": pairs / total, "evaluations_per_view": evaluations / len(seconds)}


def _case_raster(n: int, width: int, height: int, views: int = 12) -> Dict:
    from ..raster import prepare

    toy = _toy(n, views, width, height)
    return {"gaussians": n, **time_views(prepare(toy.scene, "cpu"), toy.cameras)}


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

            _, edges, codes = _stage_sp(inputs, lifted.stats, params, "cpu")
            weights, _ = _stage_pa(lifted.stats, edges, codes, params, "cpu")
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
    """Restart from cache to ready, query → target cloud latency in another process (over all
    queries, and over each text's first ask), and Ctrl-C to exit."""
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
        first = ms[:len(texts)]  # each text asked for the first time: its embedding not yet remembered
        return {"gaussians": n, "queries": queries, "restart_to_ready_s": restart_s, "sigint_to_exit_s": exit_s,
                "latency_p50_ms": float(np.percentile(ms, 50)), "latency_p99_ms": float(np.percentile(ms, 99)),
                "latency_max_ms": float(ms.max()), "first_ask_p50_ms": float(np.percentile(first, 50)),
                "first_ask_max_ms": float(first.max()), "mean_points": float(np.mean(points))}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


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
