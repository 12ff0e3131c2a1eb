"""``pairgs demo``: the node in its own process, a client asking it for objects, parts, plurals.

Generates (or reuses) the toy tabletop with language features, starts ``pairgs_node`` as a
separate process, publishes a few queries, receives the target clouds, prints a table and
writes each target as PLY plus an overlay PNG. The first run builds the model; later runs start
from its cache.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import List, Tuple

import numpy as np

from .errors import PairGSError

#: (kind, query) asked by the demo
DEMO_QUERIES: List[Tuple[str, str]] = [
    ("object", "red ball"),
    ("part", "mug handle"),
    ("plural", "red balls"),
    ("paraphrase", "a small sphere"),
    ("object", "green mug"),
    ("absent", "a banana"),
]


def ensure_scene(folder: str, n_gaussians: int = 60000, n_views: int = 40, width: int = 320,
                 height: int = 240) -> bool:
    """Generate the toy tabletop with language features unless ``folder`` already has it;
    returns whether it was generated."""
    from .encoders import make_encoder
    from .synthetic.toy import make_toy_scene, write_toy_scene

    if os.path.isfile(os.path.join(folder, "language_features", "meta.json")):
        return False
    print(f"generating the toy tabletop ({n_gaussians} Gaussians, {n_views} views) in {folder}", flush=True)
    write_toy_scene(make_toy_scene(n_gaussians=n_gaussians, n_views=n_views, width=width, height=height, seed=0),
                    folder, encoder=make_encoder("minilm"))
    return True


def run_demo(out: str = "demo_out", timeout: float = 900.0) -> int:
    from .answer import load_scene
    from .io.discovery import discover, read_cameras
    from .io.scene import write_ply
    from .raster import write_overlay_png
    from .ros.client import QueryClient

    scene_dir = os.path.join(out, "tabletop")
    ensure_scene(scene_dir)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "42")
    domain = int(env["ROS_DOMAIN_ID"])
    cached = os.path.isdir(os.path.join(scene_dir, ".pairgs_cache"))
    os.makedirs(out, exist_ok=True)
    log_path = os.path.join(out, "node.log")
    client = QueryClient(domain_id=domain)
    started = time.perf_counter()
    with open(log_path, "w", encoding="utf-8") as log:
        node = subprocess.Popen([sys.executable, "-m", "pairgs_ros.ros.node", "--ros-args", "-p", f"scene_dir:={scene_dir}"],
                                env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        print(f"node started (pid {node.pid}, ROS_DOMAIN_ID={domain}, log {log_path}); "
              f"{'loading the cached model' if cached else 'building the model (first run)'} …", flush=True)
        try:
            status = client.wait_ready(timeout)
        except (TimeoutError, RuntimeError) as exc:
            raise PairGSError(f"{exc}; see {log_path}") from None
        ready_s = time.perf_counter() - started
        stages = [stage for state, stage in client.states if state == "building" and stage]
        print(f"node ready after {ready_s:.1f} s ({status['gaussians']} Gaussians, {status['nodes']} tree nodes; "
              f"stages seen: {', '.join(dict.fromkeys(stages)) or 'none'})", flush=True)
        # The files come from the same answer path as the node's clouds, on the model it built
        # (the node runs with its default settings, which are AnswerSettings' defaults).
        loaded = load_scene(scene_dir, build=False)
        cameras = read_cameras(discover(scene_dir).cameras)
        rows = []
        for number, (kind, query) in enumerate(DEMO_QUERIES):
            last, points, latency = client.ask(query)
            latency_ms = 1000 * latency if latency else float("nan")
            if "error" in last:
                raise PairGSError(f"the node answered {query!r} with an error: {last['error']}")
            answer = loaded.answer(query)
            if not np.array_equal(points, answer.target_points):
                raise PairGSError(f"the node's target for {query!r} ({len(points)} points) differs "
                                  f"from the library's answer ({len(answer.target_points)} points)")
            levels = ",".join(str(level) for level in last["levels"]) if last["match"] else "none"
            rows.append((kind, query, len(points), last.get("match_score") or float("nan"), levels,
                         latency_ms))
            if not last["match"]:  # nothing in the scene matches: no files
                continue
            stem = os.path.join(out, f"target_{number}_{query.replace(' ', '_')}")
            target = answer.split.target
            write_ply(loaded.scene.subset(target), stem + ".ply")
            write_overlay_png(stem + ".png", loaded.scene, cameras[number % len(cameras)], target)
        print(f"\n{'kind':<11} {'query':<22} {'points':>7} {'score':>6} {'level':>6} {'latency':>10}")
        for kind, text, count, score, level, latency in rows:
            print(f"{kind:<11} {text:<22} {count:>7d} {score:>6.3f} {level:>6} {latency:>7.1f} ms")
        print(f"\ntargets written to {out}/target_*.ply and overlays to {out}/target_*.png "
              "(the same Gaussians as the node's clouds)")
    finally:
        client.close()
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
    return 0
