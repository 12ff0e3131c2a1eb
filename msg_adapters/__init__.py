"""numpy <-> ROS 2 message conversions (pure numpy plus message classes; no torch, no pipeline)."""

from .pointcloud import pointcloud2_to_xyz, xyz_to_pointcloud2

__all__ = ["pointcloud2_to_xyz", "xyz_to_pointcloud2"]
