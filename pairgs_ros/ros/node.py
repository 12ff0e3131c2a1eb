"""``pairgs_node``: a managed (lifecycle) node; text query in, grasp-ready PointCloud2 out.

Node ``pairgs`` (``~/`` = ``/pairgs/`` by default; docs/ros.md has the interface): the lifecycle
wiring over the parts of ``ros/`` (parameters, build thread, status board, answering thread,
outputs table). Configure loads the scene through the library's answer path in the build thread
and waits for it, polling for a stop, while a multi-threaded executor keeps status, diagnostics,
parameters, queries (refused while building) and ``get_state`` answered. A bad parameter or
(with autostart) a scene folder that lacks its files is one line on stderr and exit status 2;
whatever fails while configuring fails the transition, and the node stays up, unconfigured,
answering every query with the error.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import traceback
from concurrent.futures import Future

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from ..answer import load_scene
from ..errors import BuildCancelled, PairGSError
from ..io.discovery import discover
from ..params import STAGES
from ..pipeline import check_files
from . import TRANSITIONS, shim
from .answering import Answering
from .build import BuildThread
from .editing import SceneEditor
from .listener import QueryListener, spin_quietly
from .outputs import OUTPUTS, create_publishers
from .parameters import NodeParameters
from .qos import latched_qos
from .status import StatusBoard

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
#: How long shutting down waits for a cancelled build before the process exits regardless.
STOP_GRACE_S = 1.5
#: Transition labels -> the LifecycleNode method that runs them (all three shutdowns are "shutdown").
_TRIGGERS = {label: f"trigger_{label}" for label in TRANSITIONS}


def _message(exc: BaseException) -> str:
    """One line: a PairGSError's own message, else the exception's type and text (a bug)."""
    return str(exc) if isinstance(exc, PairGSError) else f"{type(exc).__name__}: {exc}"


class PairGSNode(LifecycleNodeMixin, Node):
    """See the module docstring. Raises PairGSError at construction for a bad configuration."""

    def __init__(self, **kwargs):
        # LifecycleNode itself, but with the lifecycle services in a reentrant group: get_state
        # stays answered while a configure waits for its build (_transition serialises transitions).
        Node.__init__(self, "pairgs", **kwargs)
        LifecycleNodeMixin.__init__(self, callback_group=ReentrantCallbackGroup())
        self.parameters = NodeParameters(self, on_change=self._frame)
        if self.get_parameter("autostart").value:
            check_files(discover(self._scene_dir()))  # a missing scene is exit 2 before spinning
        shim.take_change_state(self, self._on_change_state)
        self.finished: Future = Future()  # done when the node reached finalized
        self.status = StatusBoard(self.create_publisher(String, "~/status", latched_qos()),
                                  lambda: shim.lifecycle_label(self), self.get_parameter("scene_dir").value,
                                  can_publish=self.context.ok)
        self.answering = Answering(self.status, lambda: self.parameters.settings, self._now, self.get_logger())
        self.builds = BuildThread()
        self._stopping = threading.Event()
        self._warmed_up = False  # whether _prepare has answered its warm-up query in this process
        self._transition_lock = threading.Lock()
        self.status.publish()
        diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        name = f"pairgs: {self.get_fully_qualified_name()}"
        self.create_timer(1.0, lambda: diagnostics.publish(self.status.diagnostic(name, self._now())))
        self.create_service(Trigger, "~/rebuild", self._on_rebuild)
        self.create_service(Trigger, "~/clear", self._on_clear)
        self.editor = SceneEditor(self.answering, lambda: self.parameters.settings, self._now, self._prepare)
        self.create_service(Trigger, "~/remove_target", lambda request, response: self._reply(
            response, *self.editor.remove_target()))
        self.create_service(Trigger, "~/reset_edits", lambda request, response: self._reply(
            response, *self.editor.reset()))
        self.create_subscription(TransformStamped, "~/move_target", self._on_move, 10)
        self._listener = QueryListener(self, self.answering.receive)

    def destroy_node(self):
        self._listener.close()
        return super().destroy_node()

    def _now(self):
        return self.get_clock().now().to_msg()

    def _frame(self, settings) -> None:
        """The served scene's points in the frame of ``settings`` now, not in the next query."""
        loaded = self.status.state.loaded
        if loaded is not None:
            loaded.frame_points(settings.answer.sim3)

    def _scene_dir(self) -> str:
        scene_dir = self.get_parameter("scene_dir").value
        if not scene_dir:
            raise PairGSError("parameter scene_dir is not set")
        return scene_dir

    # ------------------------------------------------------------------ lifecycle

    def _on_change_state(self, request, response):
        """The ChangeState service: an unknown or unavailable transition, or one asked for while
        another runs, answers success false."""
        response.success = self._transition(request.transition.label, request.transition.id) == SUCCESS
        return response

    def _transition(self, label: str = "", transition_id: int = 0) -> TransitionCallbackReturn:
        available = dict(shim.available_transitions(self))
        label = label or available.get(transition_id, "")
        if label not in available.values() or label not in _TRIGGERS:
            self.get_logger().warning(f"transition {label or transition_id!r} is not available in state "
                                      f"{shim.lifecycle_label(self)} (available: "
                                      f"{', '.join(sorted(set(available.values())))})")
            return FAILURE
        if not self._transition_lock.acquire(blocking=False):
            self.get_logger().warning(f"transition {label!r} refused: another transition is running")
            return FAILURE
        try:
            return getattr(self, _TRIGGERS[label])()
        except shim.RCLError:
            if self.context.ok():
                raise
            return FAILURE  # shut down meanwhile (Ctrl-C): the transition cannot be announced
        finally:
            if self.context.ok():
                self.status.publish()  # the state the transition ended in
                if shim.lifecycle_label(self) == "finalized" and not self.finished.done():
                    self.finished.set_result(True)
            self._transition_lock.release()

    def autostart(self) -> None:
        """Configure, then activate (in a thread of its own: configure waits for the build)."""
        def run():
            if self._transition("configure") == SUCCESS and not self._stopping.is_set():
                self._transition("activate")

        threading.Thread(target=run, name="pairgs-autostart", daemon=True).start()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.status.update(build="configure", stage="discover", progress=0.0, error=None, note=None)
        future = self.builds.start(lambda cancel: self._load(cancel, refresh=False))
        if future is None:
            self.status.set(build=None, stage=None, progress=None, note="a cancelled build is still stopping; try again")
            return FAILURE
        while not future.done():
            if self._stopping.wait(0.05):
                return FAILURE  # stop() cancels the build
        try:
            loaded = future.result()
        except BuildCancelled:
            self.status.set(build=None, stage=None, progress=None, note="build cancelled")
            return FAILURE
        except Exception as exc:
            if not isinstance(exc, PairGSError):  # a bug, not bad input: keep the traceback in the log
                self.get_logger().error("".join(traceback.format_exception(exc)))
            self.get_logger().error(_message(exc))
            self.status.set(build=None, stage=None, progress=None, error=_message(exc))
            return FAILURE
        self.answering.publishers = create_publishers(self, latched_qos())
        self.status.set(loaded=loaded, build=None, stage=None, progress=None)
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.answering.lock:  # no answer half-published
            return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS

    on_error = on_cleanup  # a transition that raised: release everything, back to unconfigured

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.answering.lock:
            self._release()
        return SUCCESS

    def _release(self) -> None:
        self.builds.cancel(wait=STOP_GRACE_S)
        for publisher in self.answering.publishers.values():
            self.destroy_lifecycle_publisher(publisher)
        self.answering.publishers = {}
        self.answering.last_target = None
        self.status.set(loaded=None, build=None, stage=None, progress=None, rebuild_error=None)

    def stop(self) -> None:
        """Process exit: cancel any build and stop answering (the context may be gone already)."""
        self._stopping.set()
        self.answering.close()
        self.builds.cancel(wait=STOP_GRACE_S)

    # ------------------------------------------------------------------ building

    def _load(self, cancel: threading.Event, refresh: bool):
        """The scene loaded through the answer path (model built or from the cache, encoder).
        A rebuild (``refresh``) neither reads the edit log nor prepares the scene: ``_rebuilt``
        serves it with the served scene's edits, the latest, and prepares that once."""
        values = self.parameters.values()
        try:
            files = discover(self._scene_dir())
            loaded = load_scene(files=files, params=self.parameters.build_params(files),
                                text_encoder=values["text_encoder"],
                                clip_checkpoint=values["clip_checkpoint"] or None,
                                cache_dir=values["cache_dir"] or None, device=values["device"],
                                on_stage=self._on_stage, cancel=cancel, refresh=refresh, edits=not refresh)
        finally:
            # What is loaded now lives as long as the scene: keep it out of the cyclic collector's
            # sight (see main), so that a full collection over it never pauses a query.
            gc.freeze()
            gc.enable()
        if not refresh:
            self._prepare(loaded)
        self.get_logger().info(f"model ready in {loaded.seconds:.1f} s: {len(loaded.scene)} Gaussians, "
                               f"{len(loaded.model.tree)} tree nodes "
                               f"({'from the cache' if loaded.cache_hit else 'built'})")
        return loaded

    def _prepare(self, loaded):
        """``loaded`` with what queries need computed now, not in the first query: the frame's
        points, normals and colours (any output may be switched on at any time), and, once per
        process, one answer made into every output's message, unpublished: the first answer's
        lazy imports and first calls cost 360 ms at 300k Gaussians."""
        settings = self.parameters.settings
        loaded.frame_points(settings.answer.sim3)
        loaded.frame_normals(settings.answer.sim3)
        loaded.scene.colors  # a cached property of the scene
        if not self._warmed_up:
            answer = loaded.answer("warm up", settings.answer)
            for output in OUTPUTS:
                output.make(answer, Header(frame_id=settings.frame_id))
            self._warmed_up = True
        return loaded

    def _on_stage(self, stage: str) -> None:
        progress = STAGES.index(stage) / len(STAGES) if stage in STAGES else 0.0
        self.status.update(stage=stage, progress=round(progress, 2))

    def _on_rebuild(self, request, response):
        if self.status.state.loaded is None:
            response.success, response.message = False, "no model to rebuild: configure the node first"
            return response
        future = self.builds.start(lambda cancel: self._load(cancel, refresh=True))
        if future is None:
            response.success, response.message = False, "a build is already running"
            return response
        self.status.update(build="rebuild", rebuild_error=None, stage="cache", progress=0.0)
        future.add_done_callback(self._rebuilt)
        response.success, response.message = True, "rebuild started; queries are answered from the current model"
        return response

    def _rebuilt(self, future: Future) -> None:
        try:
            loaded = future.result()
        except BuildCancelled:
            self.status.update(build=None, stage=None, progress=None)
            return
        except Exception as exc:
            self.get_logger().error(f"rebuild failed, the previous model stays: {_message(exc)}")
            self.status.update(build=None, stage=None, progress=None, rebuild_error=_message(exc))
            return
        with self.answering.lock:
            current = self.status.state.loaded
            if current is not None:  # not cleaned up meanwhile; an edit made while it built stays
                self.status.update(loaded=self._prepare(loaded.with_edits(current.edits)), build=None, stage=None,
                                   progress=None)

    @staticmethod
    def _reply(response, success: bool, message: str):
        response.success, response.message = success, message
        return response

    def _on_move(self, message: TransformStamped) -> None:
        rotation, translation = message.transform.rotation, message.transform.translation
        success, reason = self.editor.move_target(message.header.frame_id, [rotation.x, rotation.y, rotation.z,
                                                                            rotation.w],
                                                  [translation.x, translation.y, translation.z])
        if not success:
            self.get_logger().warning(f"move_target refused: {reason}")
            self.answering.mailbox.record({"edit": "move", "error": reason})

    def _on_clear(self, request, response):
        if shim.lifecycle_label(self) != "active":
            response.success, response.message = False, "the node is not active"
        else:
            self.answering.clear()
            response.success, response.message = True, "published empty target and background clouds"
        return response


def main(args=None) -> int:
    # No cyclic collection while the libraries and the scene load: every full collection would
    # walk their objects; _load freezes them once loaded and collection resumes.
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
    if node.get_parameter("autostart").value:
        node.autostart()
    try:
        # Ends on Ctrl-C or SIGTERM too: rclpy's signal handlers shut the context down.
        spin_quietly(lambda: executor.spin_until_future_complete(node.finished), node.context)
    finally:
        node.stop()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def console_main() -> None:
    """``pairgs_node``: main(), then exit at once.

    Skipping the interpreter's teardown (seconds with torch and numba loaded, and a cancelled
    build thread may still sit in an import) keeps the exit within a second of a signal;
    nothing is left to write by then: models reach the cache only by an atomic rename.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console_main()
