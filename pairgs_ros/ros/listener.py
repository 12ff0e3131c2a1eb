"""``~/query`` received on a helper node with its own single-threaded executor and thread.

On the node's multi-threaded executor a query sent right after an answer waits a long time for
its callback whenever the machine is busy (rclpy's MultiThreadedExecutor, ros2/rclpy#1452; the
numbers are in docs/ros.md, Performance); a helper node spun alone receives it at once.
"""

from __future__ import annotations

import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from std_msgs.msg import String

from .qos import query_qos


def spin_quietly(spin: Callable[[], None], context) -> None:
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


class QueryListener:
    """Calls ``callback(message)`` for each std_msgs/String on ``node``'s ``~/query``.

    The helper node ``<name>_queries`` ignores the command line's remappings (``__node`` would
    rename it too) and subscribes to the name ``~/query`` resolves to on ``node``: remapping
    the node's ``~/query`` (``-r /pairgs/query:=/task/object_request``) moves the subscription.
    """

    def __init__(self, node, callback: Callable[[String], None]):
        self._node = rclpy.create_node(f"{node.get_name()}_queries", namespace=node.get_namespace(),
                                       context=node.context, use_global_arguments=False,
                                       start_parameter_services=False)
        self.topic = node.resolve_topic_name("~/query")
        self._node.create_subscription(String, self.topic, callback, query_qos())
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=spin_quietly, args=(self._executor.spin, node.context),
                                        name="pairgs-queries", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop receiving; joined before the helper node is destroyed."""
        self._executor.shutdown(timeout_sec=0.5)
        self._thread.join(timeout=1.0)
        self._node.destroy_node()
