"""RViz markers for a selection: its bounding box and a text label above it."""

from __future__ import annotations

from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray


def selection_markers(points: np.ndarray, frame_id: str, label: str, stamp: Optional[Time] = None,
                      namespace: str = "pairgs") -> MarkerArray:
    """DELETEALL, then (for a non-empty selection) a translucent box around ``points`` (N, 3) and
    a text marker ``label`` above it."""
    header = Header(frame_id=frame_id, stamp=stamp or Time())
    markers = [Marker(header=header, ns=namespace, id=0, action=Marker.DELETEALL)]
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points):
        low, high = points.min(axis=0), points.max(axis=0)
        centre, size = (low + high) / 2, np.maximum(high - low, 1e-3)
        pose = Pose(position=Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                    orientation=Quaternion(w=1.0))
        markers.append(Marker(header=header, ns=namespace, id=1, type=Marker.CUBE, action=Marker.ADD, pose=pose,
                              scale=Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                              color=ColorRGBA(r=1.0, g=0.3, b=0.1, a=0.35)))
        above = Pose(position=Point(x=float(centre[0]), y=float(centre[1]), z=float(high[2] + 0.05 * size.max() + 0.02)),
                     orientation=Quaternion(w=1.0))
        markers.append(Marker(header=header, ns=namespace, id=2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
                              pose=above, scale=Vector3(z=float(max(0.02, 0.15 * size.max()))),
                              color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0), text=label))
    return MarkerArray(markers=markers)
