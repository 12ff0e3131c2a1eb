"""numpy <-> ROS 2 message conversions (pure numpy plus message classes; no torch, no pipeline)."""

from .diagnostics import diagnostic_array
from .markers import selection_markers
from .pointcloud import (pointcloud2_to_labels, pointcloud2_to_normals, pointcloud2_to_xyz, unpack_rgb,
                         xyz_to_pointcloud2)
from .pose import pose_stamped
from .status import parse_status, status_message

__all__ = ["diagnostic_array", "parse_status", "pointcloud2_to_labels", "pointcloud2_to_normals", "pointcloud2_to_xyz",
           "pose_stamped", "selection_markers", "status_message", "unpack_rgb", "xyz_to_pointcloud2"]
