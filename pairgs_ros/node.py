"""``pairgs_node``: text query in, grasp-ready PointCloud2 out.

Node ``pairgs`` (topics under its namespace, ``~/`` = ``/pairgs/`` by default):

- sub ``~/query`` std_msgs/String: plain text, or JSON ``{"text", "mode", "min_score"}``;
- pub ``~/target`` / ``~/background`` sensor_msgs/PointCloud2: x, y, z float32 (point_step 12) of
  the selected / other Gaussians' centres in ``frame_id`` after the scene→frame sim(3);
- pub ``~/target_colored`` (adds packed rgb, point_step 16) when ``publish_colored``;
- pub ``~/status`` std_msgs/String JSON: state loading | building (stage, progress) | ready |
  error, and the last query's result or error;
- pub ``~/markers`` visualization_msgs/MarkerArray: box and label of the selection.

Every publisher is RELIABLE + TRANSIENT_LOCAL, depth 1: late subscribers get the last answer.
The model is built (or loaded from its cache) in a background thread; queries that arrive
before it is ready, or while one is answered, are coalesced to the latest.

This is the only module of the package that imports rclpy.
"""

from __future__ import annotations

import json
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
import time
import traceback
from typing import Optional

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from msg_adapters import selection_markers, status_message, xyz_to_pointcloud2

from .discovery import discover
from .errors import PairGSError
from .features import read_meta
from .pipeline import STAGES, PairGSParams, QueryEngine, build, check_files
from .query import MAX_QUERY_BYTES, MODES, check_query, make_encoder
from .scene import read_ply
from .transform import Sim3

#: name -> (default, description); PairGS hyper-parameters are declared from PairGSParams.
NODE_PARAMETERS = {
    "scene_dir": ("", "scene folder: point_cloud/, cameras.json or sparse/0, language_features/"),
    "variant": ("full", "full: contribution-weighted lifting (PairGS); fast: centre-based (PairGS-Fast)"),
    "device": ("auto", "where the tree is built: auto (CUDA when available), cpu or cuda"),
    "cache_dir": ("", "model cache folder; empty: <scene_dir>/.pairgs_cache"),
    "text_encoder": ("auto", "auto (the encoder the scene's meta.json names), minilm or openclip[:MODEL/TAG]"),
    "clip_checkpoint": ("", "local OpenCLIP checkpoint file (nothing is downloaded)"),
    "frame_id": ("map", "frame of the published clouds and markers"),
    "scene_scale": (1.0, "sim(3) scene -> frame_id: scale s (p' = s R p + t)"),
    "scene_rotation": ([0.0, 0.0, 0.0, 1.0], "sim(3) scene -> frame_id: rotation R as quaternion x, y, z, w"),
    "scene_translation": ([0.0, 0.0, 0.0], "sim(3) scene -> frame_id: translation t (metres of frame_id)"),
    "min_opacity": (0.0, "publish only Gaussians at least this opaque"),
    "query_mode": ("best", "default query mode: best (one node) or plural (all nodes near the best)"),
    "plural_margin": (0.05, "plural mode: score margin below the best"),
    "min_score": (-1.0, "select nothing when the best score is below this (-1: always select)"),
    "relevancy": (False, "score by LangSplat relevancy against canonical negatives instead of cosine"),
    "publish_background": (True, "publish ~/background (the other Gaussians)"),
    "publish_colored": (False, "publish ~/target_colored with packed rgb"),
}
_PAIRGS_PARAMETERS = ("feature_level", "pca_dim", "k", "theta_min", "theta_max", "levels", "rho_min", "tau_iou",
                      "edge_mode", "index_mode", "use_contribution", "scale_position", "clustering")


def latched_qos() -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PairGSNode(Node):
    """See the module docstring. Raises PairGSError at construction for a bad configuration."""

    def __init__(self, **kwargs):
        super().__init__("pairgs", **kwargs)
        defaults = PairGSParams()
        # dynamic_typing: "-p scene_scale:=2" (an integer) is as good as 2.0; values are checked below.
        for name, (default, description) in NODE_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=description, dynamic_typing=True))
        for name in _PAIRGS_PARAMETERS:
            self.declare_parameter(name, getattr(defaults, name), ParameterDescriptor(
                description=f"PairGS parameter {name} (see README)", dynamic_typing=True))
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        scene_dir = get("scene_dir")
        if not scene_dir:
            raise PairGSError("parameter scene_dir is not set")
        self.files = discover(scene_dir)
        check_files(self.files)
        values = {name: get(name) for name in _PAIRGS_PARAMETERS}
        values["variant"] = get("variant")
        self.params = PairGSParams.from_dict(values)
        self.sim3 = Sim3(get("scene_scale"), list(get("scene_rotation")), list(get("scene_translation")))
        self.query_mode = get("query_mode")
        if self.query_mode not in MODES:
            raise PairGSError(f"parameter query_mode={self.query_mode!r}: choose one of {', '.join(MODES)}")
        self.frame_id = get("frame_id")
        self.device = get("device")
        self.cache_dir = get("cache_dir") or None
        self.encoder_name = get("text_encoder")
        self.clip_checkpoint = get("clip_checkpoint") or None
        try:
            self.min_opacity = float(get("min_opacity"))
            self.margin = float(get("plural_margin"))
            min_score = float(get("min_score"))
        except (TypeError, ValueError) as exc:
            raise PairGSError(f"parameters min_opacity, plural_margin and min_score must be numbers ({exc})") from None
        self.min_score = None if min_score < -0.999 else min_score
        self.relevancy = bool(get("relevancy"))
        self.publish_background = bool(get("publish_background"))
        self.publish_colored = bool(get("publish_colored"))

        qos = latched_qos()
        self.target_pub = self.create_publisher(PointCloud2, "~/target", qos)
        self.background_pub = self.create_publisher(PointCloud2, "~/background", qos)
        self.colored_pub = self.create_publisher(PointCloud2, "~/target_colored", qos) if self.publish_colored else None
        self.status_pub = self.create_publisher(String, "~/status", qos)
        self.markers_pub = self.create_publisher(MarkerArray, "~/markers", qos)
        self.create_subscription(String, "~/query", self._on_query, 10)

        self.fatal = threading.Event()
        self.exit_code = 0
        self._latest: Optional[tuple] = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._status = {"state": "loading", "scene_dir": scene_dir}
        self._publish_status()
        self._worker = threading.Thread(target=self._work, name="pairgs-worker", daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ plumbing

    def _publish_status(self, **update) -> None:
        self._status.update(update)
        self.status_pub.publish(status_message(self._status))

    def _on_query(self, message: String) -> None:
        with self._lock:
            self._latest = (message.data, time.perf_counter())
        self._wake.set()

    def shutdown_worker(self) -> None:
        self._stop.set()
        self._wake.set()
        self._worker.join(timeout=5)

    # ------------------------------------------------------------------ worker

    def _load(self) -> None:
        def on_stage(stage: str) -> None:
            progress = (STAGES.index(stage) / len(STAGES)) if stage in STAGES else 0.0
            self._publish_status(state="building", stage=stage, progress=round(progress, 2))

        started = time.perf_counter()
        # The text encoder loads (mostly imports, seconds) while the model is hashed and loaded.
        encoder_name = self.encoder_name
        if encoder_name == "auto":
            encoder_name = read_meta(self.files.features).get("encoder") or "openclip"
        with ThreadPoolExecutor(max_workers=1) as pool:
            encoder = pool.submit(make_encoder, encoder_name, checkpoint=self.clip_checkpoint)
            self.scene = read_ply(self.files.ply)
            self.model = build(self.files.root, self.params, device=self.device, cache_dir=self.cache_dir,
                               progress=False, files=self.files, on_stage=on_stage)
            self._publish_status(state="building", stage="encoder", progress=1.0)
            self.engine = QueryEngine(self.model, encoder.result())
        self.engine.encoder.encode(["warm up"])  # the first forward pass is slow; not the first query's
        self.points = self.sim3.apply(self.scene.means)
        self.opaque = self.scene.opacities >= self.min_opacity
        self.get_logger().info(f"ready in {time.perf_counter() - started:.1f} s: {len(self.scene)} Gaussians, "
                               f"{len(self.model.tree)} tree nodes ({self.model.info.get('cache', 'no cache')})")
        self._publish_status(state="ready", stage=None, progress=None, nodes=len(self.model.tree),
                             gaussians=len(self.scene), timings=self.model.timings)

    def _work(self) -> None:
        try:
            self._load()
        except PairGSError as exc:
            self._fail(str(exc))
            return
        except Exception as exc:  # a bug, not bad input: keep the traceback in the log
            self.get_logger().error(traceback.format_exc())
            self._fail(f"{type(exc).__name__}: {exc}")
            return
        while not self._stop.is_set():
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                latest, self._latest = self._latest, None
            if latest is not None and not self._stop.is_set():
                self._answer(*latest)

    def _fail(self, message: str) -> None:
        self.get_logger().error(message)
        self._publish_status(state="error", message=message)
        self.exit_code = 2
        self.fatal.set()

    def _parse(self, raw: str):
        if len(raw.encode("utf-8")) > MAX_QUERY_BYTES:
            raise PairGSError(f"query is longer than {MAX_QUERY_BYTES} bytes")
        mode, min_score = self.query_mode, self.min_score
        text = raw
        if raw.lstrip().startswith("{"):
            try:
                request = json.loads(raw)
            except json.JSONDecodeError as exc:
                raise PairGSError(f"query is not valid JSON ({exc.msg} at character {exc.pos})") from None
            if not isinstance(request, dict) or not isinstance(request.get("text"), str):
                raise PairGSError('JSON query needs a "text" string')
            unknown = sorted(set(request) - {"text", "mode", "min_score"})
            if unknown:
                raise PairGSError(f"unknown JSON query field(s): {', '.join(unknown)}")
            text = request["text"]
            mode = request.get("mode", mode)
            if mode not in MODES:
                raise PairGSError(f"unknown query mode {mode!r}; choose one of {', '.join(MODES)}")
            if "min_score" in request:
                if not isinstance(request["min_score"], (int, float)):
                    raise PairGSError("min_score must be a number")
                min_score = float(request["min_score"])
        return check_query(text), mode, min_score

    def _answer(self, raw: str, received: float) -> None:
        try:
            text, mode, min_score = self._parse(raw)
            result = self.engine.query(text, mode=mode, min_score=min_score, relevancy=self.relevancy,
                                       margin=self.margin)
        except PairGSError as exc:
            self._publish_status(state="ready", last_query={"raw": raw[:200], "error": str(exc)})
            self.get_logger().warning(f"bad query: {exc}")
            return
        selected = np.zeros(len(self.scene), bool)
        selected[result.indices] = True
        target = selected & self.opaque
        header = Header(frame_id=self.frame_id, stamp=self.get_clock().now().to_msg())
        self.target_pub.publish(xyz_to_pointcloud2(self.points[target], header))
        latency = time.perf_counter() - received
        if self.colored_pub is not None:
            self.colored_pub.publish(xyz_to_pointcloud2(self.points[target], header, colors=self.scene.colors[target]))
        if self.publish_background:
            self.background_pub.publish(xyz_to_pointcloud2(self.points[~selected & self.opaque], header))
        label = f"{text} ({result.score:.2f})" if result.nodes else f"{text}: no match"
        self.markers_pub.publish(selection_markers(self.points[target], self.frame_id, label, header.stamp))
        self._publish_status(state="ready", last_query={
            **result.to_dict(), "points": int(target.sum()), "latency_ms": round(1000 * latency, 2),
            "score": result.score if result.nodes else None,
            "stamp": [header.stamp.sec, header.stamp.nanosec]})  # the clouds of this answer carry it


class QueryClient:
    """A client of a running pairgs node: publishes queries, waits for the answer (demo, tests,
    benchmark). Owns its own rclpy context so that it can live beside other ROS code."""

    def __init__(self, namespace: str = "/pairgs", domain_id: Optional[int] = None, background: bool = False):
        from msg_adapters import parse_status, pointcloud2_to_xyz

        self._parse_status, self._to_xyz = parse_status, pointcloud2_to_xyz
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("pairgs_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        qos = latched_qos()
        self.status: Optional[dict] = None
        self.statuses = 0
        self.states: list = []  # (state, stage) of every status seen, in order
        self.target: Optional[PointCloud2] = None
        self.targets: dict = {}  # (sec, nanosec) -> (cloud, time received), the latest few
        self.background: Optional[PointCloud2] = None
        # A deep queue for status: stages can follow each other faster than this client spins.
        status_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(String, f"{namespace}/status", self._on_status, status_qos)
        self.node.create_subscription(PointCloud2, f"{namespace}/target", self._on_target, qos)
        if background:
            self.node.create_subscription(PointCloud2, f"{namespace}/background",
                                          lambda m: setattr(self, "background", m), qos)
        self.publisher = self.node.create_publisher(String, f"{namespace}/query", 10)

    def _on_status(self, message: String) -> None:
        self.status = self._parse_status(message)
        self.statuses += 1
        self.states.append((self.status.get("state"), self.status.get("stage")))

    def _on_target(self, message: PointCloud2) -> None:
        self.target = message
        self.targets[(message.header.stamp.sec, message.header.stamp.nanosec)] = (message, time.perf_counter())
        while len(self.targets) > 8:
            self.targets.pop(next(iter(self.targets)))

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def wait_ready(self, timeout: float = 300.0) -> dict:
        def settled():
            return self.status is not None and self.status.get("state") in ("ready", "error")

        if not self.spin_until(settled, timeout):
            raise TimeoutError(f"pairgs node not ready after {timeout:.0f} s (last status: {self.status})")
        if self.status["state"] == "error":
            raise RuntimeError(f"pairgs node failed: {self.status.get('message')}")
        # Wait until the node also sees our query publisher, or the first query may be lost.
        self.spin_until(lambda: self.publisher.get_subscription_count() > 0, 10.0)
        return self.status

    def send(self, query) -> float:
        """Publish a query (text, or a dict sent as JSON); returns the send time."""
        data = query if isinstance(query, str) else json.dumps(query)
        sent = time.perf_counter()
        self.publisher.publish(String(data=data))
        return sent

    def ask(self, query, timeout: float = 30.0):
        """(last_query status, target points (N, 3), seconds from send to target received).

        The answer is the first status after sending whose ``last_query`` is for this text (or
        an error for it), with the target cloud of the same stamp; bad queries return their
        status and no points.
        """
        text = query if isinstance(query, str) else query.get("text", "")
        before = self.statuses
        sent = self.send(query)

        def answered():
            if self.statuses <= before or self.status is None or "last_query" not in self.status:
                return False
            last = self.status["last_query"]
            if "error" in last:
                return last.get("raw") == (text if isinstance(query, str) else json.dumps(query))[:200]
            return last.get("text") == " ".join(str(text).split()) and tuple(last.get("stamp", ())) in self.targets

        if not self.spin_until(answered, timeout):
            raise TimeoutError(f"no answer to {query!r} within {timeout:.0f} s")
        last = self.status["last_query"]
        if "error" in last:
            return last, np.zeros((0, 3), np.float32), None
        cloud, received = self.targets[tuple(last["stamp"])]
        return last, self._to_xyz(cloud), received - sent

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def main(args=None) -> int:
    rclpy.init(args=args)
    try:
        node = PairGSNode()
    except PairGSError as exc:
        print(f"[pairgs] error: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.fatal.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.shutdown_worker()
        code = node.exit_code
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def console_main() -> None:
    sys.exit(main())


if __name__ == "__main__":
    console_main()
