"""ros/messages.py and ros/qos.py: conversions survive real CDR serialization, REP numbers."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.frames import body_ned_to_base_flu, matrix_to_quat, Pose, quat_to_matrix
from vslam_weather_ros.ros import messages as m
from vslam_weather_ros.ros import qos


def _wire(msg):  # noqa: ANN001, ANN202 - any message type
    """Through the real rmw serializer and back, as a subscriber would see it."""
    return deserialize_message(serialize_message(msg), type(msg))


def _rgb(height: int = 120, width: int = 160, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def _yaw_quat(yaw_rad: float) -> np.ndarray:
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


# ----------------------------------------------------------------------------------- stamps

@pytest.mark.parametrize('stamp_ns', [0, 1, 999_999_999, 1_000_000_000,
                                      1_733_000_000_123_456_789])
def test_stamp_round_trip_is_exact(stamp_ns: int) -> None:
    msg = m.stamp_ns_to_msg(stamp_ns)
    assert 0 <= msg.nanosec < 1_000_000_000
    assert m.msg_to_stamp_ns(_wire(m.clock_msg(stamp_ns)).clock) == stamp_ns
    assert m.msg_to_stamp_ns(msg) == stamp_ns


def test_negative_stamp_is_refused() -> None:
    with pytest.raises(ParameterError, match='negative'):
        m.stamp_ns_to_msg(-1)


# ----------------------------------------------------------------------------------- images

def test_rgb_image_round_trip_bit_exact_over_cdr() -> None:
    rgb = _rgb()
    msg = _wire(m.image_msg(rgb, 1_500_000_123, 'left_camera_optical_frame'))
    assert (msg.encoding, msg.width, msg.height, msg.step) == ('rgb8', 160, 120, 480)
    assert msg.header.frame_id == 'left_camera_optical_frame'
    assert m.msg_to_stamp_ns(msg.header.stamp) == 1_500_000_123
    np.testing.assert_array_equal(m.image_to_numpy(msg), rgb)
    np.testing.assert_array_equal(m.image_to_rgb(msg), rgb)


def test_image_msg_copies_the_pixels() -> None:
    rgb = _rgb()
    msg = m.image_msg(rgb, 0, 'f')
    rgb[:] = 0  # the caller may reuse its buffer (prefetch does) once the message exists
    assert m.image_to_numpy(msg).any()


def test_image_msg_without_copy_serialises_the_same_bytes_from_a_view() -> None:
    rgb = _rgb()
    view = m.image_msg(rgb, 7, 'f', copy=False)
    copied = m.image_msg(rgb, 7, 'f')
    assert _wire(view) == _wire(copied)  # through rclpy's C conversion and the serializer
    rgb[:] = 0  # a view: what is published is the buffer at publish time
    assert not m.image_to_numpy(view).any() and m.image_to_numpy(copied).any()
    assert not m.image_to_numpy(_wire(view)).any()
    with pytest.raises(ParameterError, match='C-contiguous'):
        m.image_msg(_rgb(120, 320)[:, ::2], 0, 'f', copy=False)


def test_non_contiguous_input_is_packed() -> None:
    rgb = _rgb(120, 320)[:, ::2]
    np.testing.assert_array_equal(m.image_to_numpy(_wire(m.image_msg(rgb, 0, 'f'))), rgb)


def test_bgr_and_mono_decode_to_rgb() -> None:
    rgb = _rgb()
    bgr = m.image_msg(np.ascontiguousarray(rgb[:, :, ::-1]), 0, 'f', encoding='bgr8')
    np.testing.assert_array_equal(m.image_to_rgb(_wire(bgr)), rgb)
    mono = Image(height=2, width=3, encoding='mono8', step=3, data=bytes(range(6)))
    out = m.image_to_rgb(mono)
    assert out.shape == (2, 3, 3)
    np.testing.assert_array_equal(out[..., 1], np.arange(6).reshape(2, 3))


def test_row_padding_and_big_endian_are_honoured() -> None:
    rows = np.arange(2 * 3, dtype='>u2').reshape(2, 3)
    padded = np.zeros((2, 8), dtype=np.uint8)
    padded[:, :6] = rows.view(np.uint8)
    msg = Image(height=2, width=3, encoding='16UC1', is_bigendian=1, step=8,
                data=padded.tobytes())
    np.testing.assert_array_equal(m.image_to_numpy(msg), rows.astype(np.uint16))


def test_depth_msg_is_32fc1_metres() -> None:
    depth = np.linspace(0.5, 900.0, 12, dtype=np.float32).reshape(3, 4)
    msg = _wire(m.depth_msg(depth, 7, 'left_camera_optical_frame'))
    assert (msg.encoding, msg.step) == ('32FC1', 16)
    np.testing.assert_array_equal(m.image_to_numpy(msg), depth)


@pytest.mark.parametrize('bad, match', [
    (np.zeros((4, 4), np.uint8), 'HxWx3 uint8'),
    (np.zeros((4, 4, 3), np.float32), 'HxWx3 uint8'),
    (np.zeros((4, 4, 4), np.uint8), 'HxWx3 uint8'),
])
def test_image_msg_refuses_wrong_arrays(bad: np.ndarray, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        m.image_msg(bad, 0, 'f')


def test_image_to_numpy_refuses_bad_messages() -> None:
    with pytest.raises(ParameterError, match="'yuv422' is not supported"):
        m.image_to_numpy(Image(height=1, width=1, encoding='yuv422', step=2, data=b'ab'))
    with pytest.raises(ParameterError, match='do not hold 2 rows'):
        m.image_to_numpy(Image(height=2, width=2, encoding='rgb8', step=6, data=bytes(6)))


# ------------------------------------------------------------------------------ camera info

def test_camera_info_numbers_of_the_paper_rig() -> None:
    rig = StereoRig()
    left = _wire(m.camera_info_msg(rig, 'left', 42))
    right = _wire(m.camera_info_msg(rig, 'right', 42))
    assert left.header.frame_id == 'left_camera_optical_frame'
    assert right.header.frame_id == 'right_camera_optical_frame'
    assert (left.width, left.height, left.distortion_model) == (800, 600, 'plumb_bob')
    np.testing.assert_array_equal(left.k, [400, 0, 400, 0, 400, 300, 0, 0, 1])
    np.testing.assert_array_equal(right.r, np.eye(3).ravel())
    np.testing.assert_array_equal(right.d, np.zeros(5))
    np.testing.assert_array_equal(left.p, [400, 0, 400, 0, 0, 400, 300, 0, 0, 0, 1, 0])
    np.testing.assert_allclose(right.p, [400, 0, 400, -208, 0, 400, 300, 0, 0, 0, 1, 0])
    assert m.msg_to_stamp_ns(right.header.stamp) == 42
    back = m.camera_info_to_rig(left, right)
    assert back == rig


def test_camera_info_scales_with_resolution_and_checks_camera() -> None:
    rig = StereoRig.paper(160, 120)
    info = m.camera_info_msg(rig, 'right', 0, 'cam_r')
    assert info.header.frame_id == 'cam_r'
    np.testing.assert_allclose(np.reshape(info.p, (3, 4))[0], [80, 0, 80, -80 * 0.52])
    with pytest.raises(ParameterError, match="camera 'centre'"):
        m.camera_info_msg(rig, 'centre', 0)
    with pytest.raises(ParameterError, match='not a rectified right camera'):
        m.camera_info_to_rig(info, CameraInfo())


# ---------------------------------------------------------------------------- odometry, TF

def test_odometry_converts_airsim_ned_to_rep103() -> None:
    # Car 10 m north, 2 m east, 1 m below the start, heading east (NED yaw +90 deg).
    T_ned_body = Pose(np.array([10.0, 2.0, 1.0]), _yaw_quat(np.pi / 2))  # noqa: N806
    T_map_base = body_ned_to_base_flu(T_ned_body)  # noqa: N806
    msg = _wire(m.odometry_msg(T_map_base, 5_000, twist=([3.0, 0.0, 0.0], [0.0, 0.0, -0.1])))
    assert (msg.header.frame_id, msg.child_frame_id) == ('map', 'base_link')
    assert m.msg_to_stamp_ns(msg.header.stamp) == 5_000
    p = msg.pose.pose.position
    assert (p.x, p.y, p.z) == (10.0, -2.0, -1.0)  # FLU: east is -y, below is -z
    pose = m.odometry_to_pose(msg)
    # Heading east = turned right = yaw -90 deg in FLU: base x axis points along map -y.
    np.testing.assert_allclose(pose.rotation @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(pose.position, T_map_base.position)
    np.testing.assert_allclose(pose.quat_wxyz, T_map_base.quat_wxyz, atol=1e-15)
    assert msg.twist.twist.linear.x == 3.0 and msg.twist.twist.angular.z == -0.1
    assert not any(msg.pose.covariance)


def test_pose_message_round_trip_and_bad_orientation() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = matrix_to_quat(quat_to_matrix(rng.normal(size=4) / 2 + [1, 0, 0, 0]))
        pose = Pose(rng.normal(size=3) * 100, q)
        back = m.msg_to_pose(_wire(m.pose_to_msg(pose)))
        np.testing.assert_allclose(back.matrix(), pose.matrix(), atol=1e-12)
    msg = m.pose_to_msg(Pose.identity())
    msg.orientation.w = 0.0
    with pytest.raises(ParameterError, match='not a rotation'):
        m.msg_to_pose(msg)


def test_static_transforms_put_optical_frames_on_the_rig() -> None:
    transforms = m.static_transforms(StereoRig())
    assert [t.child_frame_id for t in transforms] == ['left_camera_optical_frame',
                                                      'right_camera_optical_frame']
    for tf, y in zip(transforms, (0.26, -0.26)):
        assert tf.header.frame_id == 'base_link'
        t = tf.transform.translation
        np.testing.assert_allclose([t.x, t.y, t.z], [0.0, y, 1.9])  # left is +y in FLU
        r = tf.transform.rotation
        rot = quat_to_matrix([r.w, r.x, r.y, r.z])
        np.testing.assert_allclose(rot @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # optical z = fwd
        np.testing.assert_allclose(rot @ [1, 0, 0], [0, -1, 0], atol=1e-12)  # optical x = right


def test_static_tf_message_is_real_or_absent() -> None:
    msg = m.static_tf_message(StereoRig())
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        assert msg is None and not m.tf2_msgs_available()
    else:
        assert isinstance(msg, TFMessage) and len(msg.transforms) == 2


def test_tf_message_stamps_move_like_a_header() -> None:
    """A TFMessage has no header: stamping and a lap's shift go to every transform's."""
    pytest.importorskip('tf2_msgs.msg', reason='tf2_msgs not generated (./scripts/setup)')
    pose = Pose(np.array([1.0, -2.0, 0.5]), np.array([0.0, 0.0, 0.0, 1.0]))
    msg = m.tf_message(pose, 5_000_000_001)
    (t,) = msg.transforms
    assert (t.header.frame_id, t.child_frame_id) == ('map', 'base_link')
    assert (t.transform.translation.x, t.transform.rotation.z) == (1.0, 1.0)
    assert m.header_stamp_ns(msg) == 5_000_000_001
    assert m.shift_header_stamps(msg, 999_999_999) and m.header_stamp_ns(msg) == 6_000_000_000
    assert m.set_header_stamp(msg, 7) and m.header_stamp_ns(msg) == 7
    odom = m.odometry_msg(pose, 10)
    assert m.shift_header_stamps(odom, -3) and m.header_stamp_ns(odom) == 7
    assert not m.shift_header_stamps(CameraInfo().roi, 1)  # nothing stamped: said so


# ------------------------------------------------------------------------------------- QoS

def test_qos_profiles() -> None:
    img = qos.image_qos()
    assert img.reliability == ReliabilityPolicy.RELIABLE and img.depth == 10
    assert qos.image_qos('best_effort', 3).reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.camera_info_qos('best_effort', 3) == qos.image_qos('best_effort', 3)
    tf = qos.static_tf_qos()
    assert tf.durability == DurabilityPolicy.TRANSIENT_LOCAL and tf.depth == 1
    assert qos.clock_qos().reliability == ReliabilityPolicy.RELIABLE
    assert qos.subscriber_qos().reliability == ReliabilityPolicy.BEST_EFFORT


def test_qos_parsing_normalises_and_validates() -> None:
    assert qos.QosSpec.from_strings('BEST-EFFORT', '20') == qos.QosSpec('best_effort', 20)
    profile = qos.qos_from_string('reliable:20')
    assert profile.depth == 20 and profile.reliability == ReliabilityPolicy.RELIABLE
    with pytest.raises(ParameterError, match="'fast' is not a QoS reliability"):
        qos.qos_from_string('fast')
    for bad in (0, -1, 2.5, True, 'ten'):
        with pytest.raises(ParameterError, match='integer >= 1'):
            qos.parse_depth(bad)
    with pytest.raises(ParameterError, match='integer >= 1'):
        qos.QosSpec('reliable', 0)
