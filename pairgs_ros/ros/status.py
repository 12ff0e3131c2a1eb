"""The node's ``~/status`` board and ``/diagnostics``, derived from one state.

The state is rclpy's lifecycle state machine (read through a callable) plus what the machine
does not know: the scene being served, the build running, why the last configure failed, a
failed rebuild. The status JSON, the diagnostic and the reason a query is refused are all
computed from it when asked for, so that no transition has to mirror the state by hand.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace
from typing import Any, Callable, Dict, Optional, Tuple

from msg_adapters import diagnostic_array, status_message

from .mailbox import COUNTS


@dataclass(frozen=True)
class BuildState:
    """What the node holds besides its lifecycle state.

    Attributes
    ----------
    loaded : LoadedScene or None
        The scene being served (pairgs_ros.answer.LoadedScene); None while unconfigured.
    build : "configure", "rebuild" or None
        The build running, if any; ``stage`` and ``progress`` (0..1) say how far it is.
    error : str or None
        Why the last configure failed (the node answers every query with it).
    note : str or None
        Why the last configure stopped without an error (a cancelled build).
    rebuild_error : str or None
        Why the last rebuild failed (the previous scene is still served).
    """

    loaded: Any = None
    build: Optional[str] = None
    stage: Optional[str] = None
    progress: Optional[float] = None
    error: Optional[str] = None
    note: Optional[str] = None
    rebuild_error: Optional[str] = None


_NO_MODEL = {"gaussians": None, "nodes": None, "cache_hit": None, "build_s": None, "timings": None, "edits": None}


class StatusBoard:
    """``~/status`` (JSON) and the diagnostic of a node whose lifecycle label ``lifecycle()`` reads.

    Thread-safe: transitions, the build thread, the query threads and the timer all use it.
    """

    def __init__(self, publisher, lifecycle: Callable[[], str], scene_dir: str, can_publish: Callable[[], bool]):
        self._publisher = publisher
        self._lifecycle = lifecycle
        self._can_publish = can_publish
        self._scene_dir = scene_dir
        self._lock = threading.RLock()
        self.state = BuildState()
        self._queries: Dict[str, Any] = {f"queries_{count}": 0 for count in COUNTS}
        self._queries.update(last_query=None, recent=[])
        self._latency_ms: Optional[float] = None

    def set(self, **changes) -> None:
        """Change the build state without publishing (a transition publishes once it is over)."""
        with self._lock:
            self.state = replace(self.state, **changes)

    def update(self, **changes) -> None:
        """Change the build state and publish."""
        with self._lock:
            self.state = replace(self.state, **changes)
            self.publish()

    def record(self, queries: Dict[str, Any]) -> None:
        """A notice of the query mailbox (``last_query`` and a counter): keep it and publish."""
        with self._lock:
            self._queries.update(queries)
            latency = queries["last_query"].get("latency_ms")
            if latency is not None:
                self._latency_ms = latency
            self.publish()

    def publish(self) -> None:
        with self._lock:
            if self._can_publish():
                self._publisher.publish(status_message(self.snapshot()))

    def snapshot(self) -> Dict[str, Any]:
        """The ``~/status`` fields (docs/ros.md lists them)."""
        with self._lock:
            state, lifecycle = self.state, self._lifecycle()
            return {"state": _state_label(state, lifecycle), "lifecycle": lifecycle, "scene_dir": self._scene_dir,
                    "stage": state.stage, "progress": state.progress, "message": state.error or state.note,
                    **(state.loaded.summary() if state.loaded is not None else _NO_MODEL),
                    "rebuilding": state.build == "rebuild", "rebuild_error": state.rebuild_error, **self._queries}

    def refusal(self) -> Optional[str]:
        """Why a query cannot be answered now (None when it can)."""
        with self._lock:
            state, lifecycle = self.state, self._lifecycle()
        if lifecycle == "active" and state.loaded is not None:
            return None
        if state.error is not None:
            return state.error
        if state.build == "configure":
            return f"the node is building its model (stage {state.stage}); queries are answered once active"
        if state.loaded is not None:
            return "the node is inactive: activate it to answer queries"
        return "the node is not configured: configure and activate it to answer queries"

    def health(self) -> Tuple[str, str, Dict[str, Any]]:
        """(level ok/warn/error, message, key-values) of the diagnostic."""
        with self._lock:
            status, latency_ms = self.snapshot(), self._latency_ms
        label = status["state"]
        if label == "error":
            level, message = "error", status["message"] or "error"
        elif label == "building" or status["rebuilding"]:
            level, message = "warn", f"building the model (stage {status['stage']})"
        elif status["rebuild_error"]:
            level, message = "warn", f"degraded: rebuild failed, serving the previous model ({status['rebuild_error']})"
        elif label == "ready":
            level, message = "ok", "ready"
        else:
            level, message = "warn", f"{label}: not answering queries"
        values = {"state": label, "lifecycle": status["lifecycle"], "gaussians": status["gaussians"],
                  "tree nodes": status["nodes"], "cache hit": status["cache_hit"], "build seconds": status["build_s"],
                  "last query latency ms": latency_ms,
                  **{f"queries {count}": status[f"queries_{count}"] for count in COUNTS}}
        return level, message, values

    def diagnostic(self, name: str, stamp=None):
        """The diagnostic_msgs/DiagnosticArray of ``health()``, named ``name``."""
        level, message, values = self.health()
        return diagnostic_array(name, level, message, values, hardware_id=self._scene_dir, stamp=stamp)


def _state_label(state: BuildState, lifecycle: str) -> str:
    """The status's ``state``: the lifecycle state as a user reads it."""
    if lifecycle == "finalized":
        return "finalized"
    if state.build == "configure":
        return "building"
    if state.loaded is not None:
        return "ready" if lifecycle == "active" else "inactive"
    return "error" if state.error is not None else "unconfigured"
