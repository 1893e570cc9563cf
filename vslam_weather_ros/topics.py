"""Default topic names and frame ids, shared by player, sim, recorder, export and evaluation.

Plain strings (no ROS import) so bag export and evaluation use exactly the names the nodes
publish.  Nodes still honour ``--ros-args -r`` remapping on top of these.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topics:
    left_image: str = '/stereo/left/image_raw'
    right_image: str = '/stereo/right/image_raw'
    left_info: str = '/stereo/left/camera_info'
    right_info: str = '/stereo/right/camera_info'
    odom: str = '/ground_truth/odom'
    clock: str = '/clock'
    tf_static: str = '/tf_static'
    #: ground truth ``map`` -> ``base_link`` per frame, as a simulator's TF tree has it
    tf: str = '/tf'

    def image(self, camera: str) -> str:
        return self.left_image if camera == 'left' else self.right_image

    def info(self, camera: str) -> str:
        return self.left_info if camera == 'left' else self.right_info


@dataclass(frozen=True)
class FrameIds:
    map: str = 'map'
    base: str = 'base_link'
    left_optical: str = 'left_camera_optical_frame'
    right_optical: str = 'right_camera_optical_frame'

    def optical(self, camera: str) -> str:
        return self.left_optical if camera == 'left' else self.right_optical


#: Message type of each default topic (ROS 2 names, as in rosbag2 metadata).
TOPIC_TYPES: dict[str, str] = {
    Topics.left_image: 'sensor_msgs/msg/Image',
    Topics.right_image: 'sensor_msgs/msg/Image',
    Topics.left_info: 'sensor_msgs/msg/CameraInfo',
    Topics.right_info: 'sensor_msgs/msg/CameraInfo',
    Topics.odom: 'nav_msgs/msg/Odometry',
    Topics.clock: 'rosgraph_msgs/msg/Clock',
}

TOPICS = Topics()
FRAME_IDS = FrameIds()
