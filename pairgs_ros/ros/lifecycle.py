"""``pairgs lifecycle STATE|get``: drive a pairgs node's lifecycle where ros2cli is not installed.

The same calls ``ros2 lifecycle set /pairgs configure`` makes: lifecycle_msgs/srv/ChangeState
and GetState on the node's services.
"""

from __future__ import annotations

from .client import NodeClient


def lifecycle_command(action: str, node: str = "/pairgs", timeout: float = 600.0) -> int:
    """Run ``action`` (a transition, or ``get``) on ``node``; print the outcome.

    Exit status 0 when the transition succeeded (or the state was read), 1 when the node
    refused or failed it (its ~/status message is printed); PairGSError (exit 2) when the node
    cannot be reached.
    """
    client = NodeClient(node, name="pairgs_lifecycle")
    try:
        if action == "get":
            print(client.lifecycle_state(timeout=min(timeout, 30.0)))
            return 0
        succeeded = client.change_state(action, timeout=timeout)
        state = client.lifecycle_state(timeout=30.0)
        if succeeded:
            print(f"{action}: done; {node} is {state}")
            return 0
        status = client.latest_status() or {}
        reason = status.get("message") or f"not possible in state {state}"
        print(f"{action}: failed; {node} is {state}: {reason}")
        return 1
    finally:
        client.close()
