"""``pairgs ask TEXT``: ask a running pairgs node from a shell where ros2cli is not installed.

What ``ros2 topic pub --once /pairgs/query ...`` and an echo of ``~/status`` and ``~/target``
do: the query is published on the node's ``~/query``, and the answer is its ``last_query``
notice with the ``~/target`` cloud of the same stamp (:class:`pairgs_ros.ros.client.QueryClient`).
"""

from __future__ import annotations

import json
import time
import warnings
from typing import Optional

import numpy as np

from ..errors import PairGSError
from .client import QueryClient


def write_points_ply(points: np.ndarray, path: str) -> None:
    """(N, 3) points as a binary PLY of ``x, y, z`` float32 vertices, atomically."""
    from plyfile import PlyData, PlyElement

    from ..io.atomic import atomic_path

    records = np.empty(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for axis, name in enumerate("xyz"):
        records[name] = points[:, axis]
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(records, "vertex")], byte_order="<").write(tmp)


def ask_command(text: str, node: str = "/pairgs", out: Optional[str] = None, timeout: float = 30.0,
                as_json: bool = False) -> int:
    """Ask ``node`` for ``text``; print the answer, write its target cloud to ``out``.

    PairGSError (exit 2) when no node listens on ``<node>/query`` within ``timeout`` seconds,
    none answers in that time, or the node answers with an error (a bad query, a refusal while
    it is not active).
    """
    started = time.monotonic()
    client = QueryClient(node.rstrip("/") or "/pairgs")
    try:
        topic = f"{client.namespace}/query"
        if not client.spin_until(lambda: client.publisher.get_subscription_count() > 0, timeout):
            raise PairGSError(f"no node listens on {topic} within {timeout:g} s (is it running, in this "
                              "ROS_DOMAIN_ID?)")
        try:
            last, points, _ = client.ask(text, timeout=max(1.0, timeout - (time.monotonic() - started)))
        except TimeoutError:
            raise PairGSError(f"{node} did not answer within {timeout:g} s (state: "
                              f"{(client.status or {}).get('state', 'unknown')})") from None
    finally:
        client.close()
    if "error" in last:
        raise PairGSError(f"the node answered with an error: {last['error']}", node)
    if as_json:
        print(json.dumps(last))
    elif last.get("nodes"):
        print(f"{text!r}: {len(points)} points, score {last['match_score']:.3f}, levels "
              f"{','.join(str(level) for level in last['levels'])}")
    else:
        print(f"{text!r}: nothing selected ({last.get('reason') or 'no match'})")
    if out:
        write_points_ply(points, out)
        if not len(points):
            warnings.warn(f"empty target for {text!r}; wrote {out} (0 points)")
        else:
            print(f"wrote {out}: {len(points)} points (the target's Gaussian centres, in the node's frame)")
    return 0
