"""TUM trajectory files: ``timestamp tx ty tz qx qy qz qw``, one pose per line.

The format evaluation tools (evo, the TUM benchmark scripts, ORB-SLAM3's ``CameraTrajectory``)
share.  Stamps are seconds with all nine nanosecond digits (written from the integer, no float
rounding); poses are REP-103: ``base`` = ``base_link`` in ``map`` (FLU, the ground-truth
odometry the player publishes), ``left_optical`` = the left camera's optical frame in ``map``
(what a camera-based SLAM system estimates, up to its own world frame).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.frames import Pose
from vslam_weather_ros.stamps import ns_to_seconds_text, seconds_text_to_ns

POSES = ('base', 'left_optical')
HEADER = '# timestamp tx ty tz qx qy qz qw'


def format_line(stamp_ns: int, position_m: Iterable[float], quat_wxyz: Iterable[float]) -> str:
    """One TUM line; ``repr`` floats, so a pose reads back bit-identical (``%.9f`` would not)."""
    x, y, z = (repr(float(v)) for v in position_m)
    w, qx, qy, qz = (repr(float(v)) for v in quat_wxyz)
    return f'{ns_to_seconds_text(stamp_ns)} {x} {y} {z} {qx} {qy} {qz} {w}'


def parse_line(text: str) -> tuple[int, np.ndarray, np.ndarray]:
    """(stamp ns, position, quaternion w-x-y-z) of one pose line (commas count as spaces).

    Raises:
        ValueError: not 8 fields, or a field that is not a number; the message says which.
    """
    fields = text.replace(',', ' ').split()
    if len(fields) != 8:
        raise ValueError(f'expected 8 values "timestamp tx ty tz qx qy qz qw", '
                         f'got {len(fields)}')
    try:
        stamp = seconds_text_to_ns(fields[0])
        values = [float(v) for v in fields[1:]]
    except ValueError as err:
        raise ValueError(f'not numeric ({err})') from err
    return stamp, np.array(values[:3]), np.array([values[6], *values[3:6]])


def write_tum(path: str | os.PathLike[str], poses: Iterable[tuple[int, Pose]]) -> int:
    """Write to a temp name and rename: a crash never leaves a half file. Returns the count."""
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.partial-{os.getpid()}')
    count = 0
    try:
        with open(tmp, 'w', newline='\n') as out:
            out.write(HEADER + '\n')
            for stamp_ns, pose in poses:
                out.write(format_line(stamp_ns, pose.position, pose.quat_wxyz) + '\n')
                count += 1
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return count


def read_tum(path: str | os.PathLike[str]) -> Iterator[tuple[int, Pose]]:
    """Parse a TUM file back (stamps to integer ns, quaternions to w-x-y-z)."""
    path = Path(path)
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        try:
            stamp, position, quat = parse_line(line)
        except ValueError as err:
            raise SequenceError(f'{path}:{n}: {err}') from err
        yield stamp, Pose(position, quat)
