"""Everything that imports rclpy: QoS, message conversion, parameters, tf input, the node and
its managed (lifecycle) variant."""
