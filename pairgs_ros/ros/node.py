"""``pairgs_node``: a managed (lifecycle) node; text query in, grasp-ready PointCloud2 out.

Node ``pairgs`` (``~/`` = ``/pairgs/`` by default); docs/ros.md has the full interface:

- sub ``~/query`` std_msgs/String: plain text, or JSON ``{"text", "mode", "min_score"}``;
- pub ``~/target``, ``~/background`` (x, y, z float32), ``~/target_colored`` (+ rgb),
  ``~/target_normals`` (+ normal_x/y/z), ``~/target_pose`` geometry_msgs/PoseStamped,
  ``~/markers`` visualization_msgs/MarkerArray: the answer, while active;
- pub ``~/status`` std_msgs/String JSON, in every state, and ``/diagnostics`` at 1 Hz;
- services ``~/rebuild`` and ``~/clear`` (std_srvs/Trigger), and the lifecycle services.

Lifecycle: configure loads the scene and builds (or loads from the cache) the model, activate
makes the answers live, deactivate refuses queries, cleanup releases the model, shutdown ends
the process from any primary state. With ``autostart`` (default) the node configures and
activates itself. Configure runs the build in its own thread and waits for it, polling for a
stop, while a multi-threaded executor keeps status, diagnostics, parameters, queries (refused
while building) and ``get_state`` answered; Ctrl-C or SIGTERM cancels a build within a view or
stage and the process exits at once, with nothing half-written in the cache.

Faults: a bad parameter or, with autostart, a scene folder that lacks its files is one line on
stderr and exit status 2 before spinning. Anything found while configuring (an unreadable file,
a missing text-encoder checkpoint, an unwritable cache folder) fails the configure transition:
``~/status`` says ``error`` with the message, the node stays up (unconfigured) and answers every
query with that error until a configure succeeds.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
import traceback
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from msg_adapters import diagnostic_array, pose_stamped, selection_markers, status_message, xyz_to_pointcloud2

from ..errors import BuildCancelled, PairGSError
from ..io.discovery import discover
from ..io.features import read_meta
from ..io.gaussians import read_gaussians
from ..params import STAGES
from ..query import parse_request
from ..target import make_target, oriented_normals, principal_pose
from .parameters import QuerySettings, build_params, check_value, declare_typed, parameter_specs
from .qos import latched_qos

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
RCLError = rclpy_implementation.RCLError
#: How long shutting down waits for a cancelled build before the process exits regardless.
STOP_GRACE_S = 1.5
#: Transition labels -> the LifecycleNode method that runs them (all three shutdowns are "shutdown").
_TRIGGERS = {"configure": "trigger_configure", "activate": "trigger_activate", "deactivate": "trigger_deactivate",
             "cleanup": "trigger_cleanup", "shutdown": "trigger_shutdown"}


def _spin_quietly(spin: Callable[[], None], context) -> None:
    """Run ``spin`` until it returns or the context shuts down (Ctrl-C, SIGTERM, the end of main);
    what rclpy raises while the context is being torn down (an executor building its wait set
    on a context shut a moment ago) is the end, not an error."""
    try:
        spin()
    except (ExternalShutdownException, KeyboardInterrupt):
        pass
    except Exception:
        if context.ok():
            raise


def _in_thread(function: Callable, name: str) -> Future:
    """Run ``function`` in a daemon thread; its result or exception in the returned future.

    Daemon, unlike concurrent.futures' workers, which the interpreter joins at exit: a build
    or an encoder import must never hold up the process once it has been told to stop.
    """
    future: Future = Future()

    def run():
        try:
            future.set_result(function())
        except BaseException as exc:  # handed to whoever reads the future
            future.set_exception(exc)

    threading.Thread(target=run, name=name, daemon=True).start()
    return future


def _query_encoder(name: str, checkpoint: Optional[str]):
    """The text encoder, set up for one short query at a time.

    OpenCLIP runs on one torch thread: a query is a single short sequence, and with two threads
    torch's workers wait on each other whenever the machine is busy (measured on 2 shared cores:
    9 ms per query with one thread, 50-900 ms with two). The build's CPU stages do not use torch.
    MiniLM runs in numpy and limits its own BLAS threads; it does not import torch at all.
    """
    from ..encoders import make_encoder

    if name.startswith("openclip"):
        import torch

        torch.set_num_threads(1)
    return make_encoder(name, checkpoint=checkpoint)


@dataclass
class Served:
    """A loaded model and what answering queries on it needs."""

    scene: Any  # GaussianScene
    model: Any  # SegmentationModel
    engine: Any  # QueryEngine
    normals: np.ndarray  # (N, 3) oriented normals in scene coordinates
    cache_hit: bool
    seconds: float


class StatusBoard:
    """The ``~/status`` JSON: one dict, updated and published under a lock (many threads write)."""

    def __init__(self, publisher, initial: Dict[str, Any]):
        self._publisher = publisher
        self._status = dict(initial)
        self._lock = threading.Lock()

    def update(self, **fields) -> None:
        with self._lock:
            self._status.update(fields)
            if rclpy.ok():
                self._publisher.publish(status_message(self._status))

    def snapshot(self) -> Dict[str, Any]:
        with self._lock:
            return dict(self._status)


class PairGSNode(LifecycleNodeMixin, Node):
    """See the module docstring. Raises PairGSError at construction for a bad configuration."""

    def __init__(self, **kwargs):
        # LifecycleNode itself, but with the lifecycle services in a reentrant group: get_state
        # stays answered while a configure waits for its build (_transition serialises transitions).
        Node.__init__(self, "pairgs", **kwargs)
        LifecycleNodeMixin.__init__(self, callback_group=ReentrantCallbackGroup())
        self.specs = parameter_specs()
        self.values = declare_typed(self, self.specs)
        self.settings = QuerySettings.from_values(self.values)
        if self.values["autostart"]:
            self._scene_files(self.values)  # a missing scene is exit 2 before spinning
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._service_change_state.callback = self._on_change_state

        self._served: Optional[Served] = None
        self._active = False
        self._stopping = threading.Event()
        self.finished: Future = Future()  # done when the node reached finalized
        self._transition_lock = threading.Lock()
        self._build_lock = threading.Lock()  # one build at a time: configure or rebuild
        self._build_cancel: Optional[threading.Event] = None
        self._build_future: Optional[Future] = None
        self._answer_lock = threading.Lock()  # held while answering; (de)activation waits for it
        self._latest: Optional[tuple] = None
        self._query_lock = threading.Lock()
        self._wake = threading.Event()
        self._frame_cache: tuple = (None, None, None)  # (served, sim3, points)
        self.counters = {"answered": 0, "dropped": 0, "refused": 0}
        self._seq = 0  # numbers every last_query, so that a client sees each answer once
        self._seq_lock = threading.Lock()
        self.last_latency_ms: Optional[float] = None
        self.outputs: Dict[str, Any] = {}

        self.status = StatusBoard(self.create_publisher(String, "~/status", latched_qos()), {
            "state": "unconfigured", "lifecycle": "unconfigured", "scene_dir": self.values["scene_dir"]})
        self.status.update()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self._start_query_listener()
        self.create_service(Trigger, "~/rebuild", self._on_rebuild)
        self.create_service(Trigger, "~/clear", self._on_clear)
        self._worker = threading.Thread(target=self._answer_loop, name="pairgs-answers", daemon=True)
        self._worker.start()

    def _start_query_listener(self) -> None:
        """~/query on a helper node ``<name>_queries`` with its own single-threaded executor and
        thread. On the node's multi-threaded executor a query sent right after an answer waited
        30–1000 ms for its callback (measured: p99 of query → target 0.8 s against 41 ms here;
        rclpy's MultiThreadedExecutor, see ros2/rclpy#1452). The helper ignores the command line's
        remappings (``__node`` would rename it too) and subscribes to this node's own name."""
        self._query_node = rclpy.create_node(f"{self.get_name()}_queries", namespace=self.get_namespace(),
                                             context=self.context, use_global_arguments=False,
                                             start_parameter_services=False)
        self._query_node.create_subscription(String, f"{self.get_fully_qualified_name()}/query", self._on_query, 10)
        self._query_executor = SingleThreadedExecutor(context=self.context)
        self._query_executor.add_node(self._query_node)
        self._query_thread = threading.Thread(target=_spin_quietly, args=(self._query_executor.spin, self.context),
                                              name="pairgs-queries", daemon=True)
        self._query_thread.start()

    def destroy_node(self):
        self._query_executor.shutdown(timeout_sec=0.5)
        self._query_thread.join(timeout=1.0)
        self._query_node.destroy_node()
        return super().destroy_node()

    # ------------------------------------------------------------------ lifecycle

    def _on_change_state(self, request, response):
        """The ChangeState service: an unknown or unavailable transition, or one asked for while
        another runs, answers success false (rclpy would raise inside the executor)."""
        response.success = self._transition(request.transition.label, request.transition.id) == SUCCESS
        return response

    def _transition(self, label: str = "", transition_id: int = 0) -> TransitionCallbackReturn:
        available = {tid: tlabel for tid, tlabel, *_ in self._state_machine.available_transitions}
        label = label or available.get(transition_id, "")
        if label not in available.values() or label not in _TRIGGERS:
            self.get_logger().warning(f"transition {label or transition_id!r} is not available in state "
                                      f"{self._state_machine.current_state[1]} (available: "
                                      f"{', '.join(sorted(set(available.values())))})")
            return FAILURE
        if not self._transition_lock.acquire(blocking=False):
            self.get_logger().warning(f"transition {label!r} refused: another transition is running")
            return FAILURE
        try:
            return getattr(self, _TRIGGERS[label])()
        except RCLError:
            if self.context.ok():
                raise
            return FAILURE  # shut down meanwhile (Ctrl-C): the transition cannot be announced
        finally:
            self._transition_lock.release()

    def autostart(self) -> None:
        """Configure, then activate (in a thread of its own: configure waits for the build)."""
        def run():
            if self._transition("configure") == SUCCESS and not self._stopping.is_set():
                self._transition("activate")

        threading.Thread(target=run, name="pairgs-autostart", daemon=True).start()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.status.update(state="building", lifecycle="configuring", stage="discover", progress=0.0, message=None)
        future = self._start_build(refresh=False)
        if future is None:
            self.status.update(state="unconfigured", lifecycle="unconfigured", stage=None, progress=None,
                               message="a cancelled build is still stopping; try again")
            return FAILURE
        while not future.done():
            if self._stopping.is_set():
                self._build_cancel.set()
                return FAILURE
            time.sleep(0.05)
        try:
            served = future.result()
        except BuildCancelled:
            self.status.update(state="unconfigured", lifecycle="unconfigured", stage=None, progress=None,
                               message="build cancelled")
            return FAILURE
        except Exception as exc:
            self._fail(exc)
            return FAILURE
        self._served = served
        qos = latched_qos()
        self.outputs = {
            "target": self.create_lifecycle_publisher(PointCloud2, "~/target", qos),
            "background": self.create_lifecycle_publisher(PointCloud2, "~/background", qos),
            "colored": self.create_lifecycle_publisher(PointCloud2, "~/target_colored", qos),
            "normals": self.create_lifecycle_publisher(PointCloud2, "~/target_normals", qos),
            "pose": self.create_lifecycle_publisher(PoseStamped, "~/target_pose", qos),
            "markers": self.create_lifecycle_publisher(MarkerArray, "~/markers", qos),
        }
        self.status.update(state="inactive", lifecycle="inactive", stage=None, progress=None, message=None,
                           **self._model_summary(served))
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers
        self._active = True
        self.status.update(state="ready", lifecycle="active")
        self._wake.set()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._answer_lock:  # no answer half-published
            self._active = False
            result = super().on_deactivate(state)
        self.status.update(state="inactive", lifecycle="inactive")
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.status.update(state="unconfigured", lifecycle="unconfigured", gaussians=None, nodes=None,
                           cache_hit=None, build_s=None, rebuilding=False, rebuild_error=None)
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._answer_lock:
            self._active = False
        self._release()
        self.status.update(state="finalized", lifecycle="finalized")
        self.finished.set_result(True)
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS  # back to unconfigured

    def _release(self) -> None:
        self._cancel_build(wait=STOP_GRACE_S)
        self._served = None
        self._frame_cache = (None, None, None)
        for publisher in self.outputs.values():
            self.destroy_lifecycle_publisher(publisher)
        self.outputs = {}

    def stop(self) -> None:
        """Process exit: cancel any build and stop answering (the context may be gone already)."""
        self._stopping.set()
        self._active = False
        self._cancel_build(wait=STOP_GRACE_S)
        self._wake.set()
        self._worker.join(timeout=0.5)

    @property
    def building(self) -> bool:
        return self._build_future is not None and not self._build_future.done()

    # ------------------------------------------------------------------ building

    def _scene_files(self, values: Dict[str, Any]):
        from ..pipeline import check_files  # pipeline imports torch: not before the node is up

        if not values["scene_dir"]:
            raise PairGSError("parameter scene_dir is not set")
        files = discover(values["scene_dir"])
        check_files(files)
        return files

    def _start_build(self, refresh: bool) -> Optional[Future]:
        """Start a build in the background (None when one runs already)."""
        with self._build_lock:
            if self.building:
                return None
            self._build_cancel = threading.Event()
            self._build_future = _in_thread(lambda: self._load(dict(self.values), refresh, self._build_cancel),
                                            "pairgs-build")
            return self._build_future

    def _cancel_build(self, wait: float) -> None:
        future = self._build_future
        if future is not None and not future.done():
            self._build_cancel.set()
            deadline = time.monotonic() + wait
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)

    def _load(self, values: Dict[str, Any], refresh: bool, cancel: threading.Event) -> Served:
        """Read the scene, build or load the model, load the text encoder (in parallel)."""
        try:
            return self._load_model(values, refresh, cancel)
        finally:
            # What is loaded now lives as long as the model: keep it out of the cyclic collector's
            # sight (see main), so that a full collection never pauses a query for its ~500k objects.
            gc.freeze()
            gc.enable()

    def _load_model(self, values: Dict[str, Any], refresh: bool, cancel: threading.Event) -> Served:
        from ..pipeline import build
        from ..query import QueryEngine

        started = time.perf_counter()
        stages = []

        def on_stage(stage: str) -> None:
            stages.append(stage)
            progress = (STAGES.index(stage) / len(STAGES)) if stage in STAGES else 0.0
            self.status.update(stage=stage, progress=round(progress, 2))

        files = self._scene_files(values)
        encoder_name = values["text_encoder"]
        if encoder_name == "auto":
            encoder_name = read_meta(files.features).get("encoder") or "openclip"
        encoder = _in_thread(lambda: _query_encoder(encoder_name, values["clip_checkpoint"] or None), "pairgs-encoder")
        # A missing checkpoint stops the build instead of waiting for it to end.
        encoder.add_done_callback(lambda f: f.exception() is not None and cancel.set())
        try:
            scene = read_gaussians(files.gaussians)
            model = build(files.root, build_params(values), device=values["device"],
                          cache_dir=values["cache_dir"] or None, progress=False, files=files, on_stage=on_stage,
                          gaussians=scene, cancel=cancel, refresh=refresh)
        except BuildCancelled:
            if encoder.done() and encoder.exception() is not None:
                raise encoder.exception() from None
            raise
        on_stage("encoder")
        engine = QueryEngine(model, encoder.result())
        engine.encoder.encode(["warm up"])  # the first forward pass is slow; not the first query's
        normals = oriented_normals(scene.quats, scene.log_scales, scene.means, model.view_centres,
                                   model.gaussian_weight)
        served = Served(scene=scene, model=model, engine=engine, normals=normals,
                        cache_hit=not any(stage in STAGES for stage in stages), seconds=time.perf_counter() - started)
        self._frame_points(served, self.settings.sim3)  # now, not in the first query
        self.get_logger().info(f"model ready in {served.seconds:.1f} s: {len(scene)} Gaussians, {len(model.tree)} "
                               f"tree nodes ({'from the cache' if served.cache_hit else 'built'})")
        return served

    def _fail(self, exc: BaseException) -> None:
        if isinstance(exc, PairGSError):
            message = str(exc)
        else:  # a bug, not bad input: keep the traceback in the log
            self.get_logger().error("".join(traceback.format_exception(exc)))
            message = f"{type(exc).__name__}: {exc}"
        self.get_logger().error(message)
        self.status.update(state="error", lifecycle="unconfigured", stage=None, progress=None, message=message)

    @staticmethod
    def _model_summary(served: Served) -> Dict[str, Any]:
        return {"gaussians": len(served.scene), "nodes": len(served.model.tree), "cache_hit": served.cache_hit,
                "build_s": round(served.seconds, 3), "timings": served.model.timings}

    def _on_rebuild(self, request, response):
        if self._served is None:
            response.success, response.message = False, "no model to rebuild: configure the node first"
            return response
        future = self._start_build(refresh=True)
        if future is None:
            response.success, response.message = False, "a build is already running"
            return response
        self.status.update(rebuilding=True, rebuild_error=None, stage="cache", progress=0.0)
        future.add_done_callback(self._rebuilt)
        response.success, response.message = True, "rebuild started; queries are answered from the current model"
        return response

    def _rebuilt(self, future: Future) -> None:
        try:
            served = future.result()
        except BuildCancelled:
            self.status.update(rebuilding=False, stage=None, progress=None)
            return
        except Exception as exc:
            message = str(exc) if isinstance(exc, PairGSError) else f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"rebuild failed, the previous model stays: {message}")
            self.status.update(rebuilding=False, stage=None, progress=None, rebuild_error=message)
            return
        if self._served is not None:  # not cleaned up meanwhile
            self._served = served
            self.status.update(rebuilding=False, stage=None, progress=None, **self._model_summary(served))

    # ------------------------------------------------------------------ parameters

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Check every value with its constraint; build parameters only while unconfigured.

        rclpy has checked the types already and sets the values once every callback agreed;
        this is the only callback, so the new values are taken here.
        """
        values = dict(self.values)
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is None:
                return SetParametersResult(successful=False, reason=f"unknown parameter {parameter.name}")
            if not spec.runtime and (self._served is not None or self.building):
                return SetParametersResult(successful=False, reason=(
                    f"parameter {parameter.name} is read-only while the node is configured; clean it up first"))
            try:
                values[parameter.name] = check_value(spec, parameter.name, parameter.value)
            except PairGSError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            settings = QuerySettings.from_values(values)
        except PairGSError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values, self.settings = values, settings
        if self._served is not None:  # a new sim(3) is applied here, not in the next query
            self._frame_points(self._served, settings.sim3)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ queries

    def _refusal(self) -> Optional[str]:
        """Why a query cannot be answered now (None when it can)."""
        if self._active and self._served is not None:
            return None
        status = self.status.snapshot()
        if status.get("state") == "error":
            return status.get("message") or "the node failed to configure"
        if status.get("state") == "building":
            return f"the node is building its model (stage {status.get('stage')}); queries are answered once active"
        if self._served is not None:
            return "the node is inactive: activate it to answer queries"
        return "the node is not configured: configure and activate it to answer queries"

    def _on_query(self, message: String) -> None:
        received = time.perf_counter()
        reason = self._refusal()
        if reason is not None:
            self._refuse(message.data, reason)
            return
        with self._query_lock:
            previous, self._latest = self._latest, (message.data, received)
        if previous is not None:
            self._post({"raw": previous[0][:200], "superseded": True,
                        "error": "superseded by a newer query before it was answered"}, count="dropped")
        self._wake.set()

    def _refuse(self, raw: str, reason: str) -> None:
        self._post({"raw": raw[:200], "error": reason, "refused": True}, count="refused")

    def _post(self, last_query: Dict[str, Any], count: Optional[str] = None) -> None:
        """Publish ``last_query`` with the next sequence number on ~/status, counting it as
        ``count`` (answered, dropped or refused) when given."""
        with self._seq_lock:
            self._seq += 1
            fields = {}
            if count is not None:
                self.counters[count] += 1
                fields[f"queries_{count}"] = self.counters[count]
            self.status.update(last_query={**last_query, "seq": self._seq}, **fields)

    def _answer_loop(self) -> None:
        while not self._stopping.is_set():
            self._wake.wait()
            self._wake.clear()
            with self._query_lock:
                latest, self._latest = self._latest, None
            if latest is None or self._stopping.is_set():
                continue
            with self._answer_lock:
                reason = self._refusal()
                if reason is not None:
                    self._refuse(latest[0], reason)
                    continue
                try:
                    self._answer(*latest)
                except Exception as exc:  # a bug must not end the answering thread
                    self.get_logger().error(traceback.format_exc())
                    self._post({"raw": latest[0][:200], "error": f"{type(exc).__name__}: {exc}"})

    def _frame_points(self, served: Served, sim3) -> np.ndarray:
        """(N, 3) float32 centres in frame_id, computed once per model and sim(3)."""
        cached_served, cached_sim3, points = self._frame_cache
        if cached_served is not served or cached_sim3 != sim3:
            points = sim3.apply(served.scene.means)
            self._frame_cache = (served, sim3, points)
        return points

    def _answer(self, raw: str, received: float) -> None:
        served, settings = self._served, self.settings
        try:
            request = parse_request(raw, mode=settings.query_mode, min_score=settings.min_score)
            result = served.engine.query(request.text, mode=request.mode, min_score=request.min_score,
                                         relevancy=settings.relevancy, margin=settings.margin,
                                         reject_absent=settings.reject_absent)
        except PairGSError as exc:
            self._post({"raw": raw[:200], "error": str(exc)})
            self.get_logger().warning(f"bad query: {exc}")
            return
        points = self._frame_points(served, settings.sim3)
        split = make_target(result.indices, points, served.scene.opacities, settings.target,
                            served.model.gaussian_weight)
        header = Header(frame_id=settings.frame_id, stamp=self.get_clock().now().to_msg())
        target = points[split.target]
        self.outputs["target"].publish(xyz_to_pointcloud2(target, header))
        latency = time.perf_counter() - received
        pose = principal_pose(target)
        self.outputs["pose"].publish(pose_stamped(header, pose.centroid, pose.quaternion) if pose else
                                     pose_stamped(header))
        if settings.publish_normals:
            rotation = settings.sim3.matrix / settings.sim3.scale
            self.outputs["normals"].publish(xyz_to_pointcloud2(target, header,
                                                               normals=served.normals[split.target] @ rotation.T))
        if settings.publish_colored:
            self.outputs["colored"].publish(xyz_to_pointcloud2(target, header,
                                                               colors=served.scene.colors[split.target]))
        if settings.publish_background:
            self.outputs["background"].publish(xyz_to_pointcloud2(points[split.background], header))
        label = f"{request.text} ({result.score:.2f})" if result.nodes else f"{request.text}: no match"
        box = (pose.box_centre, pose.box_size, pose.quaternion) if pose else None
        self.outputs["markers"].publish(selection_markers(settings.frame_id, label, header.stamp, box=box))
        self.last_latency_ms = round(1000 * latency, 2)
        self._post(count="answered", last_query={
            **result.to_dict(), "raw": raw[:200], "selected": int(len(result.indices)),
            "points": int(len(split.target)), "dropped": split.dropped, "latency_ms": self.last_latency_ms,
            "score": result.score if result.nodes else None,
            "pose": None if pose is None else {"position": pose.centroid.tolist(),
                                               "orientation": pose.quaternion.tolist()},
            "stamp": [header.stamp.sec, header.stamp.nanosec]})  # the clouds of this answer carry it

    def _on_clear(self, request, response):
        with self._answer_lock:
            if not self._active:
                response.success, response.message = False, "the node is not active"
                return response
            header = Header(frame_id=self.settings.frame_id, stamp=self.get_clock().now().to_msg())
            empty = xyz_to_pointcloud2(np.zeros((0, 3), np.float32), header)
            for name in ("target", "background"):
                self.outputs[name].publish(empty)
            self.outputs["colored"].publish(xyz_to_pointcloud2(np.zeros((0, 3)), header, colors=np.zeros((0, 3))))
            self.outputs["normals"].publish(xyz_to_pointcloud2(np.zeros((0, 3)), header, normals=np.zeros((0, 3))))
            self.outputs["pose"].publish(pose_stamped(header))
            self.outputs["markers"].publish(selection_markers(self.settings.frame_id, "", header.stamp))
            self._post({"cleared": True, "points": 0, "stamp": [header.stamp.sec, header.stamp.nanosec]})
        response.success, response.message = True, "published empty target and background clouds"
        return response

    # ------------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        status = self.status.snapshot()
        state = status.get("state")
        if state == "error":
            level, message = "error", status.get("message") or "error"
        elif state == "building" or status.get("rebuilding"):
            level, message = "warn", f"building the model (stage {status.get('stage')})"
        elif status.get("rebuild_error"):
            level, message = "warn", f"degraded: rebuild failed, serving the previous model ({status['rebuild_error']})"
        elif state == "ready":
            level, message = "ok", "ready"
        else:
            level, message = "warn", f"{state}: not answering queries"
        values = {"state": state, "lifecycle": status.get("lifecycle"), "gaussians": status.get("gaussians"),
                  "tree nodes": status.get("nodes"), "cache hit": status.get("cache_hit"),
                  "build seconds": status.get("build_s"), "last query latency ms": self.last_latency_ms,
                  "queries answered": self.counters["answered"], "queries dropped": self.counters["dropped"],
                  "queries refused": self.counters["refused"]}
        self.diagnostics_pub.publish(diagnostic_array(f"pairgs: {self.get_fully_qualified_name()}", level, message,
                                                      values, hardware_id=self.values["scene_dir"],
                                                      stamp=self.get_clock().now().to_msg()))


def main(args=None) -> int:
    # No cyclic collection while the libraries and the model load: each full collection over
    # their objects took 0.1-0.5 s; _load freezes them once loaded and collection resumes.
    gc.disable()
    rclpy.init(args=args)
    try:
        node = PairGSNode()
    except PairGSError as exc:
        print(f"[pairgs] error: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    if node.values["autostart"]:
        node.autostart()
    try:
        # Ends on Ctrl-C or SIGTERM too: rclpy's signal handlers shut the context down.
        _spin_quietly(lambda: executor.spin_until_future_complete(node.finished), node.context)
    finally:
        node.stop()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def console_main() -> None:
    """``pairgs_node``: main(), then exit at once.

    Skipping the interpreter's teardown (1-3 s with torch and numba loaded, and a cancelled
    build thread may still sit in an import) keeps the exit within a second of a signal;
    nothing is left to write by then: models reach the cache only by an atomic rename.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console_main()
