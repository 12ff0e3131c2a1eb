"""pairgs_ros: PairGS open-vocabulary 3D Gaussian segmentation, as a library and a ROS 2 node.

The library (everything but ``pairgs_ros.node``) never imports rclpy.
"""

from .errors import PairGSError
from .scene import Camera, GaussianScene

__all__ = ["Camera", "GaussianScene", "PairGSError"]
__version__ = "0.1.0"
