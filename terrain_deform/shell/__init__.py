"""ROS-free node logic: what the node decides, testable without rclpy or numba."""
