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

Parameters are declared with their types; a value of the wrong type or out of range is one
line on stderr and exit status 2 before any work starts.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Dict, Optional

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from msg_adapters import selection_markers, status_message, xyz_to_pointcloud2

from ..encoders import make_encoder
from ..errors import PairGSError
from ..io.discovery import discover
from ..io.features import read_meta
from ..io.gaussians import read_gaussians
from ..params import (
    BOOLEAN,
    PARAM_CONSTRAINTS,
    STAGES,
    TEXT,
    FloatList,
    Interval,
    Options,
    PairGSParams,
)
from ..pipeline import build, check_files
from ..query import MODES, QueryEngine, parse_request
from ..target import split_selection
from ..transform import Sim3
from .qos import latched_qos


@dataclass(frozen=True)
class ParameterSpec:
    default: Any
    constraint: Any
    description: str


#: The node's own parameters; the PairGS hyper-parameters below are declared from PairGSParams.
NODE_PARAMETERS: Dict[str, ParameterSpec] = {
    "scene_dir": ParameterSpec("", TEXT, "scene folder: point_cloud/, cameras.json or sparse/0, language_features/"),
    "variant": ParameterSpec("full", PARAM_CONSTRAINTS["variant"],
                             "full: contribution-weighted lifting (PairGS); fast: centre-based (PairGS-Fast)"),
    "device": ParameterSpec("auto", Options(("auto", "cpu", "cuda")),
                            "where the tree is built: auto (CUDA when available), cpu or cuda"),
    "cache_dir": ParameterSpec("", TEXT, "model cache folder; empty: <scene_dir>/.pairgs_cache"),
    "text_encoder": ParameterSpec("auto", TEXT,
                                  "auto (the encoder the scene's meta.json names), minilm or openclip[:MODEL/TAG]"),
    "clip_checkpoint": ParameterSpec("", TEXT, "local OpenCLIP checkpoint file (nothing is downloaded)"),
    "frame_id": ParameterSpec("map", TEXT, "frame of the published clouds and markers"),
    "scene_scale": ParameterSpec(1.0, Interval("float", 0, closed="neither"),
                                 "sim(3) scene -> frame_id: scale s (p' = s R p + t)"),
    "scene_rotation": ParameterSpec([0.0, 0.0, 0.0, 1.0], FloatList(4),
                                    "sim(3) scene -> frame_id: rotation R as quaternion x, y, z, w"),
    "scene_translation": ParameterSpec([0.0, 0.0, 0.0], FloatList(3),
                                       "sim(3) scene -> frame_id: translation t (metres of frame_id)"),
    "min_opacity": ParameterSpec(0.0, Interval("float", 0, 1), "publish only Gaussians at least this opaque"),
    "query_mode": ParameterSpec("best", Options(MODES),
                                "default query mode: best (one node) or plural (all nodes near the best)"),
    "plural_margin": ParameterSpec(0.05, Interval("float", 0, 2), "plural mode: score margin below the best"),
    "min_score": ParameterSpec(-1.0, Interval("float", -1, 1),
                               "select nothing when the best score is below this (-1: always select)"),
    "relevancy": ParameterSpec(False, BOOLEAN,
                               "score by LangSplat relevancy against canonical negatives instead of cosine"),
    "publish_background": ParameterSpec(True, BOOLEAN, "publish ~/background (the other Gaussians)"),
    "publish_colored": ParameterSpec(False, BOOLEAN, "publish ~/target_colored with packed rgb"),
}
PAIRGS_NODE_PARAMETERS = ("feature_level", "pca_dim", "k", "theta_min", "theta_max", "levels", "rho_min", "tau_iou",
                          "edge_mode", "index_mode", "use_contribution", "scale_position", "clustering")
_ROS_TYPES = {"int": ParameterType.PARAMETER_INTEGER, "float": ParameterType.PARAMETER_DOUBLE,
              "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
              "floats": ParameterType.PARAMETER_DOUBLE_ARRAY}


def parameter_specs() -> Dict[str, ParameterSpec]:
    """Every parameter the node declares, with its default, constraint and description."""
    defaults = PairGSParams()
    specs = dict(NODE_PARAMETERS)
    for name in PAIRGS_NODE_PARAMETERS:
        specs[name] = ParameterSpec(getattr(defaults, name), PARAM_CONSTRAINTS[name],
                                    f"PairGS parameter {name} (see docs/method.md)")
    return specs


def declare_typed(node: Node, specs: Dict[str, ParameterSpec]) -> Dict[str, Any]:
    """Declare ``specs`` on ``node`` with their ROS types; the values, checked.

    A whole number given for a floating-point parameter (``-p scene_scale:=2``) is taken as
    that number, as a user means it. rclpy has no public way to look at an override before
    declaring, hence ``_parameter_overrides``.
    """
    overrides = node._parameter_overrides
    values = {}
    for name, spec in specs.items():
        kind = spec.constraint.kind
        given = overrides.get(name)
        if given is not None and kind in ("float", "floats"):
            if given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
            elif given.type_ == Parameter.Type.INTEGER_ARRAY:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in given.value])
        descriptor = ParameterDescriptor(description=spec.description, type=_ROS_TYPES[kind])
        default = [float(v) for v in spec.default] if kind == "floats" else spec.default
        try:
            value = node.declare_parameter(name, default, descriptor).value
        except InvalidParameterTypeException:
            got = overrides[name]
            raise PairGSError(f"parameter {name}={got.value!r}: expected {_type_word(kind)}, "
                              f"got {got.type_.name.lower().replace('_', ' ')}") from None
        values[name] = spec.constraint.check(name, list(value) if kind == "floats" else value)
    return values


def _type_word(kind: str) -> str:
    return {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
            "floats": "a list of numbers"}[kind]


class PairGSNode(Node):
    """See the module docstring. Raises PairGSError at construction for a bad configuration."""

    def __init__(self, **kwargs):
        super().__init__("pairgs", **kwargs)
        values = declare_typed(self, parameter_specs())
        if not values["scene_dir"]:
            raise PairGSError("parameter scene_dir is not set")
        self.files = discover(values["scene_dir"])
        check_files(self.files)
        self.params = PairGSParams.from_dict({name: values[name] for name in PAIRGS_NODE_PARAMETERS + ("variant",)})
        self.sim3 = Sim3(values["scene_scale"], values["scene_rotation"], values["scene_translation"])
        self.query_mode = values["query_mode"]
        self.frame_id = values["frame_id"]
        self.device = values["device"]
        self.cache_dir = values["cache_dir"] or None
        self.encoder_name = values["text_encoder"]
        self.clip_checkpoint = values["clip_checkpoint"] or None
        self.min_opacity = values["min_opacity"]
        self.margin = values["plural_margin"]
        self.min_score = None if values["min_score"] <= -1.0 else values["min_score"]
        self.relevancy = values["relevancy"]
        self.publish_background = values["publish_background"]
        self.publish_colored = values["publish_colored"]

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
        self._status = {"state": "loading", "scene_dir": values["scene_dir"]}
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
            self.scene = read_gaussians(self.files.gaussians)
            self.model = build(self.files.root, self.params, device=self.device, cache_dir=self.cache_dir,
                               progress=False, files=self.files, on_stage=on_stage, gaussians=self.scene)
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

    def _answer(self, raw: str, received: float) -> None:
        try:
            request = parse_request(raw, mode=self.query_mode, min_score=self.min_score)
            result = self.engine.query(request.text, mode=request.mode, min_score=request.min_score,
                                       relevancy=self.relevancy, margin=self.margin)
        except PairGSError as exc:
            self._publish_status(state="ready", last_query={"raw": raw[:200], "error": str(exc)})
            self.get_logger().warning(f"bad query: {exc}")
            return
        split = split_selection(result.indices, len(self.scene), self.opaque)
        header = Header(frame_id=self.frame_id, stamp=self.get_clock().now().to_msg())
        target_points = self.points[split.target]
        self.target_pub.publish(xyz_to_pointcloud2(target_points, header))
        latency = time.perf_counter() - received
        if self.colored_pub is not None:
            self.colored_pub.publish(xyz_to_pointcloud2(target_points, header, colors=self.scene.colors[split.target]))
        if self.publish_background:
            self.background_pub.publish(xyz_to_pointcloud2(self.points[split.background], header))
        label = f"{request.text} ({result.score:.2f})" if result.nodes else f"{request.text}: no match"
        self.markers_pub.publish(selection_markers(target_points, self.frame_id, label, header.stamp))
        self._publish_status(state="ready", last_query={
            **result.to_dict(), "points": int(len(split.target)), "latency_ms": round(1000 * latency, 2),
            "score": result.score if result.nodes else None,
            "stamp": [header.stamp.sec, header.stamp.nanosec]})  # the clouds of this answer carry it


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
