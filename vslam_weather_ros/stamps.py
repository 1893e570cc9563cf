"""Integer-nanosecond time stamps and ``builtin_interfaces/Time``, exactly.

Every reader of ROS messages here (rclpy, rosbags, mcap_ros2) decodes a stamp as an object with
``sec`` and ``nanosec``; every writer wants the pair back.  Ground truth and estimates are
associated by stamp, so the conversion must be integer arithmetic (a float second loses
nanoseconds after ~100 days of epoch time) and must be the same everywhere: one definition
instead of the ``sec * 1e9 + nanosec`` that export, the recorder and the trajectory readers
each spelled out.
"""

from __future__ import annotations

import math
from typing import Protocol

NS_PER_S = 1_000_000_000


class StampLike(Protocol):
    """What any of the readers' decoded ``builtin_interfaces/Time`` provides."""

    sec: int
    nanosec: int


def stamp_to_ns(stamp: StampLike) -> int:
    """A decoded ``builtin_interfaces/Time`` (or a header's stamp) -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def split_ns(stamp_ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    return divmod(int(stamp_ns), NS_PER_S)


def seconds_text_to_ns(text: str) -> int:
    """``'12.000000123'`` -> 12000000123 exactly (a float would lose ns on epoch stamps)."""
    raw = text.strip()
    if not raw or any(c in raw for c in 'eEnN'):  # exponent, nan, inf: go through float
        value = float(raw)
        if not math.isfinite(value):
            raise ValueError(f'stamp {raw!r} is not finite')
        return int(round(value * 1e9))
    sign = -1 if raw.startswith('-') else 1
    whole, _, frac = raw.lstrip('+-').partition('.')
    if not (whole or frac) or not (whole or '0').isdigit() or (frac and not frac.isdigit()):
        raise ValueError(f'stamp {raw!r} is not a number')
    frac9 = (frac + '000000000')[:9]
    rounding = 1 if len(frac) > 9 and frac[9] >= '5' else 0
    return sign * (int(whole or '0') * NS_PER_S + int(frac9) + rounding)


def ns_to_seconds_text(stamp_ns: int) -> str:
    """Integer nanoseconds -> ``sec.nnnnnnnnn``, all nine digits (TUM files, CSV trajectories)."""
    sign = '-' if stamp_ns < 0 else ''
    secs, nsec = split_ns(abs(int(stamp_ns)))
    return f'{sign}{secs}.{nsec:09d}'


__all__ = ['NS_PER_S', 'StampLike', 'ns_to_seconds_text', 'seconds_text_to_ns', 'split_ns',
           'stamp_to_ns']
