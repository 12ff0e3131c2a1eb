"""RViz markers for a selection: its oriented bounding box and a text label above it."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray


def _quaternion(xyzw: Sequence[float]) -> Quaternion:
    x, y, z, w = (float(v) for v in xyzw)
    return Quaternion(x=x, y=y, z=z, w=w)


def selection_markers(frame_id: str, label: str, stamp: Optional[Time] = None, box=None,
                      namespace: str = "pairgs") -> MarkerArray:
    """DELETEALL, then (when ``box`` is given) a translucent box and a text marker ``label``
    above it.

    ``box`` is ``(centre (3,), size (3,), quaternion (x, y, z, w))``: the box's centre, its edge
    lengths along its own axes and its orientation in ``frame_id``.
    """
    header = Header(frame_id=frame_id, stamp=stamp or Time())
    markers = [Marker(header=header, ns=namespace, id=0, action=Marker.DELETEALL)]
    if box is not None:
        centre, size, quaternion = (np.asarray(v, np.float64) for v in box)
        pose = Pose(position=Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                    orientation=_quaternion(quaternion))
        markers.append(Marker(header=header, ns=namespace, id=1, type=Marker.CUBE, action=Marker.ADD, pose=pose,
                              scale=Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                              color=ColorRGBA(r=1.0, g=0.3, b=0.1, a=0.35)))
        top = centre[2] + _vertical_half_extent(size, quaternion)
        above = Pose(position=Point(x=float(centre[0]), y=float(centre[1]), z=float(top + 0.05 * size.max() + 0.02)),
                     orientation=Quaternion(w=1.0))
        markers.append(Marker(header=header, ns=namespace, id=2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
                              pose=above, scale=Vector3(z=float(max(0.02, 0.15 * size.max()))),
                              color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0), text=label))
    return MarkerArray(markers=markers)


def _vertical_half_extent(size: np.ndarray, quaternion: np.ndarray) -> float:
    """Half the height (along the frame's z) of a box of edge lengths ``size`` so rotated."""
    x, y, z, w = quaternion / np.linalg.norm(quaternion)
    third_row = np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])
    return float(np.abs(third_row) @ size / 2)
