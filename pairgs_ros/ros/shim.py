"""Every private rclpy hook the node uses, in one place (rclpy Jazzy); each says why it is needed.

When rclpy changes one of them, this is the file to update.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Tuple

from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter

#: What rclpy raises when a transition is announced on a context shut down a moment ago (Ctrl-C
#: during a configure); the C extension's error type is exported nowhere public.
RCLError = rclpy_implementation.RCLError


def parameter_overrides(node: Node) -> Dict[str, Parameter]:
    """The command line's and params file's values, before they are declared: rclpy has no
    public way to look at (or retype) an override before ``declare_parameter`` rejects it."""
    return node._parameter_overrides


def take_change_state(node, callback: Callable) -> None:
    """Answer the ChangeState service with ``callback``: rclpy's own handler raises inside the
    executor for an unavailable transition and runs a second transition beside a running one."""
    node._service_change_state.callback = callback


def lifecycle_label(node) -> str:
    """The state machine's current state label (``unconfigured``, ``configuring``, ``active``, …):
    rclpy keeps it only in the private state machine (``get_state`` is a service, for clients)."""
    return node._state_machine.current_state[1]


def available_transitions(node) -> List[Tuple[int, str]]:
    """(id, label) of the transitions available now, to refuse the others with a reason."""
    return [(tid, label) for tid, label, *_ in node._state_machine.available_transitions]
