"""A client of a running ``pairgs_node``: send a query, wait for its answer.

Used by the demo, the tests and the node benchmark, and by anyone who wants a query from Python
without writing the subscriptions by hand.
"""

from __future__ import annotations

import json
import time
from typing import Optional

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from msg_adapters import parse_status, pointcloud2_to_xyz

from .qos import latched_qos


class QueryClient:
    """Publishes queries to a running pairgs node and waits for the answers.

    Owns its own rclpy context, so that it can live beside other ROS code in one process.
    """

    def __init__(self, namespace: str = "/pairgs", domain_id: Optional[int] = None, background: bool = False):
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
        self.node.create_subscription(String, f"{namespace}/status", self._on_status, latched_qos(depth=100))
        self.node.create_subscription(PointCloud2, f"{namespace}/target", self._on_target, qos)
        if background:
            self.node.create_subscription(PointCloud2, f"{namespace}/background",
                                          lambda m: setattr(self, "background", m), qos)
        self.publisher = self.node.create_publisher(String, f"{namespace}/query", 10)

    def _on_status(self, message: String) -> None:
        self.status = parse_status(message)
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
        return last, pointcloud2_to_xyz(cloud), received - sent

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
