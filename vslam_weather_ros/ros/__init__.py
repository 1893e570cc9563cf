"""The ROS side of the package: message conversion and QoS profiles (imports rclpy/msgs)."""
