"""QoS profiles of the package's topics, and a validated parser for QoS parameters.

Images default to reliable keep-last 10 (what ``ros2 bag`` and most SLAM wrappers subscribe
with); ``best_effort`` matches the sensor-data profile for lossy links.  A best-effort
subscriber matches either publisher, so recorders and VO subscribe best-effort unless they
must be lossless.  CameraInfo always uses its image's profile so the two never mismatch
(a reliable-only subscriber would otherwise get images but no intrinsics, silently).
"""

from __future__ import annotations

from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vslam_weather_ros.errors import ParameterError

RELIABILITIES: dict[str, ReliabilityPolicy] = {
    'reliable': ReliabilityPolicy.RELIABLE,
    'best_effort': ReliabilityPolicy.BEST_EFFORT,
}


def parse_reliability(value: str, name: str = 'qos') -> ReliabilityPolicy:
    """``'reliable'`` / ``'best_effort'`` (case and ``-`` tolerant) -> policy.

    Raises ParameterError naming the parameter and the accepted values otherwise.
    """
    key = str(value).strip().lower().replace('-', '_')
    if key == 'besteffort':
        key = 'best_effort'
    if key not in RELIABILITIES:
        raise ParameterError(
            f'parameter {name}: {value!r} is not a QoS reliability; use reliable or best_effort')
    return RELIABILITIES[key]


def parse_depth(value: int | str, name: str = 'qos_depth') -> int:
    """A history depth: an integer >= 1 (``'20'`` accepted; ``2.5``, ``True``, ``0`` not)."""
    if isinstance(value, bool) or isinstance(value, float) and not value.is_integer():
        raise ParameterError(f'parameter {name}: {value!r} must be an integer >= 1')
    try:
        depth = int(value)
    except (TypeError, ValueError) as err:
        raise ParameterError(f'parameter {name}: {value!r} is not an integer >= 1') from err
    if depth < 1:
        raise ParameterError(f'parameter {name}: {value!r} must be an integer >= 1')
    return depth


@dataclass(frozen=True)
class QosSpec:
    """What a user can choose for the stream topics: reliability and history depth."""

    reliability: str = 'reliable'
    depth: int = 10

    def __post_init__(self) -> None:
        parse_reliability(self.reliability)
        parse_depth(self.depth)

    @classmethod
    def from_strings(cls, reliability: str, depth: int | str = 10) -> QosSpec:
        """Validated constructor; normalises spelling (``BEST-EFFORT`` -> ``best_effort``)."""
        policy = parse_reliability(reliability)
        name = next(k for k, v in RELIABILITIES.items() if v == policy)
        return cls(reliability=name, depth=parse_depth(depth))

    def profile(self) -> QoSProfile:
        return image_qos(self.reliability, self.depth)


def qos_from_string(value: str, depth: int = 10) -> QoSProfile:
    """A stream profile from a parameter string.

    Accepts ``reliable`` or ``best_effort``, optionally with a depth suffix (``reliable:20``);
    raises ParameterError naming the value otherwise.
    """
    text = str(value)
    if ':' in text:
        text, depth_text = text.split(':', 1)
        depth = parse_depth(depth_text.strip())
    return QosSpec.from_strings(text, depth).profile()


def image_qos(reliability: str = 'reliable', depth: int = 10) -> QoSProfile:
    """Images (and anything per frame): keep-last ``depth``, volatile."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=parse_depth(depth),
                      reliability=parse_reliability(reliability),
                      durability=DurabilityPolicy.VOLATILE)


def camera_info_qos(reliability: str = 'reliable', depth: int = 10) -> QoSProfile:
    """Same as the image's profile, on purpose (see module docstring)."""
    return image_qos(reliability, depth)


def odometry_qos(reliability: str = 'reliable', depth: int = 10) -> QoSProfile:
    return image_qos(reliability, depth)


def static_tf_qos() -> QoSProfile:
    """``/tf_static``: reliable, transient-local, depth 1, so late joiners still get the rig.

    That is what tf2's StaticTransformBroadcaster and every TransformListener use.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def tf_qos() -> QoSProfile:
    """``/tf``: reliable, volatile, keep-last 100: tf2's DynamicBroadcasterQoS."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def clock_qos() -> QoSProfile:
    """``/clock``: reliable keep-last 10, like ``ros2 bag play --clock``.

    rclpy's TimeSource subscribes best-effort depth 1, which matches a reliable publisher;
    reliable also serves rclcpp nodes that subscribe reliable.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def subscriber_qos(depth: int = 10) -> QoSProfile:
    """Best-effort keep-last: matches both reliable and best-effort publishers."""
    return image_qos('best_effort', depth)
