"""numpy arrays and :class:`~vslam_weather_ros.frames.Pose` <-> ROS messages, in one place.

Every node (player, sim, recorder, VO) builds and reads its messages here, so the frame
conventions (REP-103 ``map``/``base_link``, optical frames), the stamp arithmetic and the
CameraInfo numbers cannot drift apart between publishers and subscribers.

Images are the hot path: an 800x600 rgb8 frame is 1.44 MB, and the generated message's
``data`` setter would turn a plain sequence into an ``array.array`` element by element.  We
hand it an ``array.array('B')`` filled with one ``frombytes`` from the numpy buffer (one
memcpy, ~1 ms), which the setter stores as-is.  Reading goes the other way without a copy:
``np.frombuffer`` over the message's ``array.array``.

A publisher that owns its pixel buffer until the message is sent (the live sim node, whose
camera processes render into shared memory) can skip even that copy: ``image_msg(...,
copy=False)`` stores a flat ``memoryview`` of the array as ``data``.  rclpy's C conversion
takes any buffer (``PyObject_GetBuffer`` + one ``memcpy`` into the C message), so the pixels
are then copied once between the renderer and DDS instead of twice.
"""

from __future__ import annotations

import array
from functools import lru_cache
import importlib
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose as PoseMsg
from geometry_msgs.msg import Transform, TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

from vslam_weather_ros.camera import CAMERAS, StereoRig
from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.frames import base_to_optical, Pose, quat_normalize
from vslam_weather_ros.stamps import split_ns
from vslam_weather_ros.stamps import stamp_to_ns as msg_to_stamp_ns
from vslam_weather_ros.topics import FRAME_IDS


#: Default frame ids (REP-105, from ``topics.FRAME_IDS``); nodes take them as parameters.
MAP_FRAME = FRAME_IDS.map
BASE_FRAME = FRAME_IDS.base


def optical_frame(camera: str) -> str:
    """``left_camera_optical_frame`` / ``right_camera_optical_frame``."""
    _check_camera(camera)
    return FRAME_IDS.optical(camera)


# ------------------------------------------------------------------------------------- stamps

def stamp_ns_to_msg(stamp_ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` (exact: no float on the way)."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ParameterError(f'stamp {stamp_ns} ns is negative; ROS time starts at 0')
    sec, nanosec = split_ns(stamp_ns)
    return Time(sec=sec, nanosec=nanosec)


def clock_msg(stamp_ns: int) -> Clock:
    return Clock(clock=stamp_ns_to_msg(stamp_ns))


# ------------------------------------------------------------------------------------- images

#: encoding -> (channels, numpy dtype) for what :func:`image_to_numpy` understands.
_ENCODINGS: dict[str, tuple[int, np.dtype]] = {
    'rgb8': (3, np.dtype(np.uint8)),
    'bgr8': (3, np.dtype(np.uint8)),
    'mono8': (1, np.dtype(np.uint8)),
    '8UC1': (1, np.dtype(np.uint8)),
    'mono16': (1, np.dtype(np.uint16)),
    '16UC1': (1, np.dtype(np.uint16)),
    '32FC1': (1, np.dtype(np.float32)),
}


def _bytes_array(buffer: np.ndarray) -> array.array:
    """One memcpy of a C-contiguous array into the ``array.array('B')`` messages store."""
    out = array.array('B')
    out.frombytes(memoryview(np.ascontiguousarray(buffer)).cast('B'))
    return out


def image_msg(rgb: np.ndarray, stamp_ns: int, frame_id: str, *,
              encoding: str = 'rgb8', copy: bool = True) -> Image:
    """An ``rgb8`` (or ``bgr8``) Image from an HxWx3 uint8 array, without per-pixel Python.

    Args:
        rgb: HxWx3 uint8, channels in the order ``encoding`` names.
        stamp_ns: header stamp in integer nanoseconds.
        frame_id: the camera's optical frame.
        encoding: ``rgb8`` (default, what the player publishes) or ``bgr8`` (OpenCV order).
        copy: False: ``data`` is a view of ``rgb`` (C-contiguous), not an ``array.array``
            copy; publish the message before ``rgb`` changes, and do not keep it.
    """
    if encoding not in ('rgb8', 'bgr8'):
        raise ParameterError(f'image_msg: encoding {encoding!r} is not rgb8 or bgr8')
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ParameterError(
            f'image_msg: expected an HxWx3 uint8 array, got shape {rgb.shape} {rgb.dtype}')
    if not copy and not rgb.flags.c_contiguous:
        raise ParameterError('image_msg: copy=False needs a C-contiguous array')
    return _image(rgb, stamp_ns, frame_id, encoding, copy)


def depth_msg(depth_m: np.ndarray, stamp_ns: int, frame_id: str) -> Image:
    """A ``32FC1`` depth Image in metres (REP-118) from an HxW float32 array."""
    if depth_m.ndim != 2:
        raise ParameterError(f'depth_msg: expected an HxW array, got shape {depth_m.shape}')
    return _image(depth_m.astype(np.float32, copy=False), stamp_ns, frame_id, '32FC1')


def _image(pixels: np.ndarray, stamp_ns: int, frame_id: str, encoding: str,
           copy: bool = True) -> Image:
    msg = Image()
    msg.header.stamp = stamp_ns_to_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    channels = pixels.shape[2] if pixels.ndim == 3 else 1
    msg.step = int(pixels.shape[1] * pixels.itemsize * channels)
    if copy:
        msg.data = _bytes_array(pixels)
    else:
        # The generated setter would copy anything but an array.array; rclpy reads ``data``
        # through the property and accepts any buffer, so the view goes to DDS as it is.
        msg._data = memoryview(pixels).cast('B')
    return msg


def image_to_numpy(msg: Image) -> np.ndarray:
    """The pixels of an Image as an array in the message's own layout (a view, no copy).

    Returns HxWx3 for ``rgb8``/``bgr8`` (channel order as encoded), HxW for single-channel
    encodings (``mono8``, ``mono16``/``16UC1``, ``32FC1``).  Row padding (``step`` larger than
    a packed row) is honoured.  Use :func:`image_to_rgb` to get RGB whatever the encoding.
    """
    if msg.encoding not in _ENCODINGS:
        raise ParameterError(f'image encoding {msg.encoding!r} is not supported; '
                             f'expected one of {", ".join(_ENCODINGS)}')
    channels, dtype = _ENCODINGS[msg.encoding]
    if msg.is_bigendian and dtype.itemsize > 1:
        dtype = dtype.newbyteorder('>')
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes or len(msg.data) < step * height:
        raise ParameterError(
            f'image {width}x{height} {msg.encoding}: step {step} and {len(msg.data)} data bytes '
            f'do not hold {height} rows of {row_bytes} bytes')
    raw = np.frombuffer(msg.data, dtype=np.uint8, count=step * height).reshape(height, step)
    pixels = raw[:, :row_bytes].view(dtype)
    return pixels.reshape(height, width, channels) if channels > 1 else pixels


def image_to_rgb(msg: Image) -> np.ndarray:
    """HxWx3 uint8 RGB from an ``rgb8`` (view), ``bgr8`` or ``mono8`` Image (converted)."""
    pixels = image_to_numpy(msg)
    if msg.encoding == 'rgb8':
        return pixels
    if msg.encoding == 'bgr8':
        return pixels[:, :, ::-1]
    if msg.encoding in ('mono8', '8UC1'):
        return np.repeat(pixels[:, :, None], 3, axis=2)
    raise ParameterError(f'image encoding {msg.encoding!r} is not a colour image')


# -------------------------------------------------------------------------------- camera info

def _check_camera(camera: str) -> None:
    if camera not in CAMERAS:
        raise ParameterError(f'camera {camera!r} is not one of {", ".join(CAMERAS)}')


def camera_info_msg(rig: StereoRig, camera: str, stamp_ns: int,
                    frame_id: Optional[str] = None) -> CameraInfo:
    """Build the CameraInfo of one camera of the rectified pair: K, R = I, D = 0 (plumb_bob), P.

    The right camera's P carries Tx = -fx * baseline, as ``stereo_image_proc`` and ORB-SLAM3's
    ROS wrappers expect of a rectified pair.
    """
    _check_camera(camera)
    msg = CameraInfo()
    msg.header.stamp = stamp_ns_to_msg(stamp_ns)
    msg.header.frame_id = frame_id if frame_id is not None else optical_frame(camera)
    msg.width, msg.height = int(rig.width), int(rig.height)
    msg.distortion_model = 'plumb_bob'
    msg.d = [0.0] * 5
    msg.k = [float(v) for v in rig.K.ravel()]
    msg.r = [float(v) for v in np.eye(3).ravel()]
    msg.p = [float(v) for v in rig.P(camera).ravel()]
    return msg


def camera_info_to_rig(left: CameraInfo, right: CameraInfo) -> StereoRig:
    """The rig a pair of CameraInfo messages describes (baseline from the right P's Tx).

    Lets a subscriber (VO, recorder) take intrinsics from the wire instead of assuming them;
    the mount height is not on the wire and keeps the rig's default.
    """
    fx = float(right.p[0])
    if fx <= 0 or right.p[3] >= 0:
        raise ParameterError(
            f'right CameraInfo P has fx={fx}, Tx={right.p[3]}: not a rectified right camera')
    return StereoRig(width=int(left.width), height=int(left.height), fx=float(left.k[0]),
                     fy=float(left.k[4]), cx=float(left.k[2]), cy=float(left.k[5]),
                     baseline_m=-float(right.p[3]) / fx)


# ---------------------------------------------------------------------------------- poses/odom

def pose_to_msg(pose: Pose) -> PoseMsg:
    msg = PoseMsg()
    _fill_pose(msg.position, msg.orientation, pose)
    return msg


def msg_to_pose(msg: PoseMsg) -> Pose:
    """``geometry_msgs/Pose`` -> :class:`Pose` (quaternion normalised, w >= 0)."""
    return _pose_from(msg.position, msg.orientation)


def _fill_pose(position, orientation, pose: Pose) -> None:  # noqa: ANN001 - msg fields
    x, y, z = (float(v) for v in pose.position)
    position.x, position.y, position.z = x, y, z
    w, qx, qy, qz = (float(v) for v in quat_normalize(pose.quat_wxyz))
    orientation.w, orientation.x, orientation.y, orientation.z = w, qx, qy, qz


def _pose_from(position, orientation) -> Pose:  # noqa: ANN001 - msg fields
    q = np.array([orientation.w, orientation.x, orientation.y, orientation.z], dtype=float)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ParameterError(f'orientation {q.tolist()} (w, x, y, z) is not a rotation')
    return Pose(np.array([position.x, position.y, position.z], dtype=float), quat_normalize(q))


def odometry_msg(T_map_base: Pose, stamp_ns: int, frame_id: str = MAP_FRAME,  # noqa: N803
                 child_frame_id: str = BASE_FRAME,
                 twist: Optional[tuple[Sequence[float], Sequence[float]]] = None) -> Odometry:
    """Ground-truth Odometry of ``base_link`` in ``map`` (both REP-103 FLU).

    Args:
        T_map_base: car pose; convert AirSim NED poses with ``frames.body_ned_to_base_flu``.
        stamp_ns: the frame's stamp, shared with its images.
        frame_id: parent frame.
        child_frame_id: the car frame; the twist (if any) is expressed in it, per REP-105.
        twist: ``(linear_mps, angular_radps)`` 3-vectors in ``child_frame_id``; zero if None.
            Covariances stay zero: this is ground truth.
    """
    msg = Odometry()
    msg.header.stamp = stamp_ns_to_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    _fill_pose(msg.pose.pose.position, msg.pose.pose.orientation, T_map_base)
    if twist is not None:
        (vx, vy, vz), (wx, wy, wz) = ((float(v) for v in part) for part in twist)
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        lin.x, lin.y, lin.z = vx, vy, vz
        ang.x, ang.y, ang.z = wx, wy, wz
    return msg


def odometry_to_pose(msg: Odometry) -> Pose:
    """``T_<frame_id>_<child_frame_id>`` of an Odometry message (the recorder's/evaluation's)."""
    return _pose_from(msg.pose.pose.position, msg.pose.pose.orientation)


# ------------------------------------------------------------------------------------------ TF

def transform_stamped(T_parent_child: Pose, stamp_ns: int, frame_id: str,  # noqa: N803
                      child_frame_id: str) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = stamp_ns_to_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.transform = Transform()
    _fill_pose(msg.transform.translation, msg.transform.rotation, T_parent_child)
    return msg


def static_transforms(rig: StereoRig, stamp_ns: int = 0, base_frame: str = BASE_FRAME,
                      optical_frames: Optional[dict[str, str]] = None) -> list[TransformStamped]:
    """``base_link`` -> left/right optical frames of the rig (geometry_msgs only)."""
    frames = optical_frames or {cam: optical_frame(cam) for cam in CAMERAS}
    return [transform_stamped(base_to_optical(rig.mount_ned(cam)), stamp_ns, base_frame,
                              frames[cam]) for cam in CAMERAS]


@lru_cache(maxsize=1)
def tf2_msgs_available() -> bool:
    """Whether ``tf2_msgs`` imports; the PyPI Jazzy wheels do not ship it."""
    try:
        import tf2_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True


def static_tf_message(rig: StereoRig, stamp_ns: int = 0, base_frame: str = BASE_FRAME,
                      optical_frames: Optional[dict[str, str]] = None):  # noqa: ANN201
    """A ``tf2_msgs/TFMessage`` for ``/tf_static``, or None when tf2_msgs is not installed.

    Returns None rather than a look-alike type: a fake TFMessage would publish on a topic
    no TF listener could decode.  Callers log the absence once.
    """
    if not tf2_msgs_available():
        return None
    from tf2_msgs.msg import TFMessage

    return TFMessage(transforms=static_transforms(rig, stamp_ns, base_frame, optical_frames))


def tf_message(T_map_base: Pose, stamp_ns: int, frame_id: str = MAP_FRAME,  # noqa: N803
               child_frame_id: str = BASE_FRAME):  # noqa: ANN201
    """A ``tf2_msgs/TFMessage`` for ``/tf`` with the one ground-truth transform, or None.

    None when tf2_msgs is not installed, as :func:`static_tf_message`.
    """
    if not tf2_msgs_available():
        return None
    from tf2_msgs.msg import TFMessage

    return TFMessage(transforms=[transform_stamped(T_map_base, stamp_ns, frame_id,
                                                   child_frame_id)])


# ------------------------------------------------------------------------------- by type name

def message_class(type_name: str):  # noqa: ANN201 - a generated message class
    """``'sensor_msgs/msg/Image'`` (or ``sensor_msgs/Image``) -> the generated Python class.

    What ``rosidl_runtime_py.utilities.get_message`` does; that package is not among the PyPI
    wheels.  Raises ParameterError naming the type when it is not installed.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3 or not all(parts):
        raise ParameterError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as err:
        raise ParameterError(f'message type {type_name!r} is not installed ({err})') from err


def _headers(msg) -> list:  # noqa: ANN001 - any message
    """The message's header, or each transform's of a ``TFMessage`` (which has none itself)."""
    header = getattr(msg, 'header', None)
    if header is not None:
        return [header]
    return [t.header for t in getattr(msg, 'transforms', ())]


def set_header_stamp(msg, stamp_ns: int) -> bool:  # noqa: ANN001 - any message
    """Overwrite the header stamp(s) (see :func:`_headers`); returns whether there were any."""
    headers = _headers(msg)
    stamp = stamp_ns_to_msg(stamp_ns)
    for header in headers:
        header.stamp = stamp
    return bool(headers)


def shift_header_stamps(msg, shift_ns: int) -> bool:  # noqa: ANN001 - any message
    """Move every header stamp (see :func:`_headers`) by ``shift_ns``: a replay's next lap."""
    headers = _headers(msg)
    for header in headers:
        header.stamp = stamp_ns_to_msg(msg_to_stamp_ns(header.stamp) + shift_ns)
    return bool(headers)


def header_stamp_ns(msg) -> Optional[int]:  # noqa: ANN001 - any message
    headers = _headers(msg)
    return msg_to_stamp_ns(headers[0].stamp) if headers else None
