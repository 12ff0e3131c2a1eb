"""The ROS 2 side: the node, its QoS and a query client. The only package that imports rclpy."""

#: The lifecycle transitions asked for by label (``pairgs lifecycle``, the ChangeState service);
#: kept here, free of rclpy, so that the command line can offer them without loading ROS.
TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")
