"""numpy <-> ROS 2 message conversions (pure numpy plus message classes; no torch, no pipeline)."""

from .markers import selection_markers
from .pointcloud import pointcloud2_to_xyz, unpack_rgb, xyz_to_pointcloud2
from .status import parse_status, status_message

__all__ = ["parse_status", "pointcloud2_to_xyz", "selection_markers", "status_message", "unpack_rgb",
           "xyz_to_pointcloud2"]
