"""The target's pose as geometry_msgs/PoseStamped."""

from __future__ import annotations

from typing import Optional, Sequence

from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from std_msgs.msg import Header


def pose_stamped(header: Header, position: Optional[Sequence[float]] = None,
                 quaternion: Optional[Sequence[float]] = None) -> PoseStamped:
    """A pose at ``position`` with orientation ``quaternion`` (x, y, z, w); without them, the
    "no target" pose: the origin with the zero quaternion, which no consumer can mistake for a
    rotation (tf2 and RViz reject it)."""
    if position is None:
        return PoseStamped(header=header, pose=Pose(orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)))
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return PoseStamped(header=header, pose=Pose(position=Point(x=x, y=y, z=z),
                                                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
