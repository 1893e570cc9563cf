"""``/tf`` with the ground truth ``map`` -> ``base_link``: the car in the TF tree, per frame.

Why: RViz, tf2 listeners and ``ros2 run tf2_ros tf2_echo map left_camera_optical_frame`` expect
a simulator's car in the TF tree, as AirSim's and CARLA's ROS bridges and the TUM RGB-D bags
put it: the ground-truth pose on ``/tf``, the sensors static under it (``/tf_static``).  With
both, the cameras' optical frames resolve in ``map`` at every frame's stamp.

A SLAM node that itself broadcasts a transform *to* ``base_link`` (``odom`` -> ``base_link``)
would give the frame two parents; give the sim and the player ``publish_tf:=false`` then.
``/ground_truth/odom`` carries the same pose either way.  QoS as tf2's broadcaster: reliable,
keep-last 100 (``qos.tf_qos``).
"""

from __future__ import annotations

from typing import Optional

from rclpy.node import Node
from rclpy.publisher import Publisher

from vslam_weather_ros.ros import messages, qos
from vslam_weather_ros.topics import TOPICS

MISSING_TF2_MSGS = ('tf2_msgs is not installed: not publishing /tf (the ground truth is on '
                    '{odom} alone); ./scripts/setup generates it on the PyPI wheels, a Jazzy '
                    'install has it (apt install ros-jazzy-tf2-msgs)')


def create_tf_publisher(node: Node) -> Optional[Publisher]:
    """The ``/tf`` publisher, or None after one log line when ``tf2_msgs`` is missing.

    Messages come from :func:`messages.tf_message` (None exactly when this returns None).
    """
    if not messages.tf2_msgs_available():
        node.get_logger().info(MISSING_TF2_MSGS.format(odom=TOPICS.odom))
        return None
    from tf2_msgs.msg import TFMessage

    return node.create_publisher(TFMessage, TOPICS.tf, qos.tf_qos())
