"""Clients of a running ``pairgs_node``: send a query and wait for its answer, call its services,
drive its lifecycle.

Used by the demo, the tests, the node benchmark and ``pairgs lifecycle``, and by anyone who wants
these from Python without writing the subscriptions and service calls by hand (ros2cli does the
same from a shell where it is installed).
"""

from __future__ import annotations

import json
import time
from typing import Any, Dict, List, Optional

import numpy as np
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import Trigger

from msg_adapters import parse_status, pointcloud2_to_xyz

from ..errors import PairGSError
from .qos import latched_qos, query_qos

#: lifecycle transitions by the label ``pairgs lifecycle`` takes
#: Transition label -> its id; shutdown: 0, the node picks the one of its state (by label)
TRANSITION_IDS = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
                  "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP,
                  "shutdown": 0}


class NodeClient:
    """Service calls to a pairgs node; owns its own rclpy context, so that it can live beside
    other ROS code in one process. ``namespace`` is the node's full name, ``domain_id`` the
    ROS_DOMAIN_ID (None: the environment's)."""

    def __init__(self, namespace: str = "/pairgs", domain_id: Optional[int] = None, name: str = "pairgs_client"):
        self.namespace = namespace.rstrip("/")
        self.domain_id = domain_id
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients = {}

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def call(self, service: str, kind, request=None, timeout: float = 30.0):
        """The response of ``~/service`` (type ``kind``); PairGSError when the node does not
        offer it or does not answer within ``timeout`` seconds."""
        name = f"{self.namespace}/{service}"
        if name not in self._clients:
            self._clients[name] = self.node.create_client(kind, name)
        client = self._clients[name]
        deadline = time.monotonic() + timeout
        if not self.spin_until(client.service_is_ready, timeout):
            raise PairGSError(f"no service {name} within {timeout:.0f} s (is the node running, "
                              "in this ROS_DOMAIN_ID?)")
        future = client.call_async(request if request is not None else kind.Request())
        if not self.spin_until(future.done, max(0.0, deadline - time.monotonic())):
            raise PairGSError(f"service {name} did not answer within {timeout:.0f} s")
        return future.result()

    def trigger(self, service: str, timeout: float = 30.0):
        """(success, message) of a std_srvs/Trigger service such as ``rebuild`` or ``clear``."""
        response = self.call(service, Trigger, timeout=timeout)
        return response.success, response.message

    def set_parameters(self, values: Dict[str, Any], timeout: float = 30.0) -> Dict[str, str]:
        """Set the node's parameters (types as given: 2.0 for a float); the reason for each one
        the node rejected (empty when all were set)."""
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                                    for name, value in values.items()])
        results = self.call("set_parameters", SetParameters, request, timeout=timeout).results
        return {name: result.reason for name, result in zip(values, results) if not result.successful}

    def lifecycle_state(self, timeout: float = 30.0) -> str:
        """The node's lifecycle state label (unconfigured, inactive, active, finalized, …)."""
        return self.call("get_state", GetState, timeout=timeout).current_state.label

    def change_state(self, label: str, timeout: float = 600.0) -> bool:
        """Run a transition (``configure``, ``activate``, ``deactivate``, ``cleanup``,
        ``shutdown``); whether it succeeded. Configure returns once the model is built."""
        if label not in TRANSITION_IDS:
            raise PairGSError(f"unknown transition {label!r}; choose one of {', '.join(TRANSITION_IDS)}")
        request = ChangeState.Request(transition=Transition(id=TRANSITION_IDS[label], label=label))
        return self.call("change_state", ChangeState, request, timeout=timeout).success

    def latest_status(self, timeout: float = 10.0) -> Optional[dict]:
        """The node's current ~/status (latched), or None when none arrives within ``timeout``."""
        received = []
        subscription = self.node.create_subscription(String, f"{self.namespace}/status",
                                                     lambda m: received.append(parse_status(m)), latched_qos())
        try:
            self.spin_until(lambda: bool(received), timeout)
        finally:
            self.node.destroy_subscription(subscription)
        return received[-1] if received else None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class QueryClient(NodeClient):
    """Publishes queries to a running pairgs node and waits for the answers."""

    def __init__(self, namespace: str = "/pairgs", domain_id: Optional[int] = None, background: bool = False,
                 query_topic: Optional[str] = None):
        super().__init__(namespace, domain_id)
        qos = latched_qos()
        self.status: Optional[dict] = None
        self.statuses = 0
        self.states: list = []  # (state, stage) of every status seen, in order
        self.answers: List[dict] = []  # every last_query seen, in order (each once, by its seq)
        self._last_seq = None
        self.target: Optional[PointCloud2] = None
        self.targets: dict = {}  # (sec, nanosec) -> (cloud, time received), the latest few
        self.background: Optional[PointCloud2] = None
        # A deep queue for status: stages can follow each other faster than this client spins.
        self.node.create_subscription(String, f"{self.namespace}/status", self._on_status, latched_qos(depth=100))
        self.node.create_subscription(PointCloud2, f"{self.namespace}/target", self._on_target, qos)
        if background:
            self.node.create_subscription(PointCloud2, f"{self.namespace}/background",
                                          lambda m: setattr(self, "background", m), qos)
        # ``query_topic``: where the node's ~/query was remapped to, if it was.
        self.publisher = self.node.create_publisher(String, query_topic or f"{self.namespace}/query", query_qos())

    def _on_status(self, message: String) -> None:
        self.status = parse_status(message)
        self.statuses += 1
        self.states.append((self.status.get("state"), self.status.get("stage")))
        last = self.status.get("last_query")
        if last is not None and last.get("seq") != self._last_seq:
            self._last_seq = last.get("seq")
            self.answers.append(last)

    def _on_target(self, message: PointCloud2) -> None:
        self.target = message
        self.targets[(message.header.stamp.sec, message.header.stamp.nanosec)] = (message, time.perf_counter())
        while len(self.targets) > 8:
            self.targets.pop(next(iter(self.targets)))

    def wait_state(self, states, timeout: float) -> dict:
        """The first status whose state is in ``states``; TimeoutError after ``timeout`` s."""
        if not self.spin_until(lambda: self.status is not None and self.status.get("state") in states, timeout):
            raise TimeoutError(f"pairgs node not in {'/'.join(states)} after {timeout:.0f} s "
                               f"(last status: {self.status})")
        return self.status

    def wait_ready(self, timeout: float = 300.0) -> dict:
        status = self.wait_state(("ready", "error"), timeout)
        if status["state"] == "error":
            raise RuntimeError(f"pairgs node failed: {status.get('message')}")
        # Wait until the node also sees our query publisher, or the first query may be lost.
        self.spin_until(lambda: self.publisher.get_subscription_count() > 0, 10.0)
        return status

    def send(self, query) -> float:
        """Publish a query (text, or a dict sent as JSON); returns the send time."""
        data = query if isinstance(query, str) else json.dumps(query)
        sent = time.perf_counter()
        self.publisher.publish(String(data=data))
        return sent

    def answer_to(self, query, since: int = 0) -> Optional[dict]:
        """The first answer at or after ``answers[since]`` to ``query`` (text or dict; a dict
        with an ``id`` is matched by it), if any; an answer with clouds counts once its target
        cloud has arrived."""
        request_id = query.get("id") if isinstance(query, dict) else None
        raw = (query if isinstance(query, str) else json.dumps(query))[:200]
        for last in self.answers[since:]:
            mine = last.get("raw") == raw if request_id is None else last.get("id") == request_id
            if mine and ("error" in last or tuple(last.get("stamp", ())) in self.targets):
                return last
        return None

    def ask(self, query, timeout: float = 30.0):
        """(last_query status, target points (N, 3), seconds from send to target received).

        The answer is the first ``last_query`` after sending for this exact request: the
        result with the target cloud of the same stamp, or an ``error`` (a bad query, a
        refusal when the node is not active, ``superseded`` when a newer query replaced it
        before it was answered), which comes with no points and no latency.
        """
        since = len(self.answers)
        sent = self.send(query)
        if not self.spin_until(lambda: self.answer_to(query, since) is not None, timeout):
            raise TimeoutError(f"no answer to {query!r} within {timeout:.0f} s")
        last = self.answer_to(query, since)
        if "error" in last:
            return last, np.zeros((0, 3), np.float32), None
        cloud, received = self.targets[tuple(last["stamp"])]
        return last, pointcloud2_to_xyz(cloud), received - sent
