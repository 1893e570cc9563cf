"""Recording: ROS messages (as serialized bytes) -> rosbag2 MCAP and/or native folders.

Core only (no rclpy): the recorder node hands raw CDR bytes to :class:`~.session.Recorder`;
export from a bag reuses the same stereo assembler.
"""
