"""``/tf_static`` for the stereo rig: what tf2_ros's StaticTransformBroadcaster does, in rclpy.

``tf2_ros`` is C++ and not among the PyPI wheels, but ``tf2_msgs`` is (``./scripts/setup``
generates it into the venv when it is missing; a Jazzy install has it), and a static broadcaster
is only a publisher: reliable, transient-local, depth 1 (``qos.static_tf_qos``), one message
holding every static transform, sent once.  DDS keeps that sample for as long as the publisher
lives, so a ``TransformListener`` (or ``ros2 topic echo``) that joins later still receives it.

The two transforms are ``base_link`` (REP 103: x forward, y left, z up) to
``{left,right}_camera_optical_frame`` (z forward, x right, y down) at the rig's mounts: see
:func:`vslam_weather_ros.ros.messages.static_transforms`.
"""

from __future__ import annotations

from typing import Optional

from rclpy.node import Node
from rclpy.publisher import Publisher

from vslam_weather_ros.camera import CAMERAS, StereoRig
from vslam_weather_ros.ros import messages, qos
from vslam_weather_ros.topics import TOPICS

MISSING_TF2_MSGS = ('tf2_msgs is not installed: not publishing /tf_static (./scripts/setup '
                    'generates it on the PyPI wheels; on a Jazzy install: apt install '
                    'ros-jazzy-tf2-msgs); base_link -> optical frames are the rig mounts '
                    '(NED, m): {mounts}')


def publish_static_rig_tf(node: Node, rig: StereoRig, stamp_ns: int) -> Optional[Publisher]:
    """Latch ``base_link`` -> both optical frames on ``/tf_static`` now; keep the publisher.

    Returns the publisher (the latched sample lives as long as it does), or None after one log
    line when ``tf2_msgs`` is missing: a look-alike type would reach no TF listener.
    ``stamp_ns`` is the header stamp (static transforms hold at every time; tf2 ignores it).
    """
    msg = messages.static_tf_message(rig, stamp_ns)
    if msg is None:
        mounts = ', '.join(f'{cam} {rig.mount_ned(cam).tolist()}' for cam in CAMERAS)
        node.get_logger().info(MISSING_TF2_MSGS.format(mounts=mounts))
        return None
    publisher = node.create_publisher(type(msg), TOPICS.tf_static, qos.static_tf_qos())
    publisher.publish(msg)
    return publisher
