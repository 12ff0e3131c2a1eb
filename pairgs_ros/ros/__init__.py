"""The ROS 2 side: the node, its QoS and a query client. The only package that imports rclpy."""
