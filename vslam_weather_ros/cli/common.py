"""What every core CLI shares: ROS-argument stripping and the one-line error convention.

These tools run with or without ROS on the path (``ros2 run`` or plain Python), so they cannot
lean on ``rclpy.utilities.remove_ros_args``; ``ros2 launch`` still appends ``--ros-args ...``
to them, which argparse must never see.
"""

from __future__ import annotations

import signal
import sys
from typing import Sequence


def strip_ros_args(argv: Sequence[str]) -> list[str]:
    """Drop ``--ros-args ... [--]`` as ``rclpy.utilities.remove_ros_args`` does, without rclpy."""
    out: list[str] = []
    inside = False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif not inside:
            out.append(arg)
    return out


def cli_argv(argv: Sequence[str] | None) -> list[str]:
    """Program arguments without the program name and without ROS arguments.

    With ``argv=None`` we are the process's real command line, so also let SIGPIPE end us the
    Unix way: ``evaluate ... | head`` then stops quietly instead of a BrokenPipeError traceback.
    """
    if argv is None and hasattr(signal, 'SIGPIPE'):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    return strip_ros_args(list(sys.argv[1:] if argv is None else argv))


def print_error(prog: str, message: object) -> None:
    """The one-line error every executable prints for bad input (exit 1, or 2 for flags)."""
    print(f'{prog}: error: {message}', file=sys.stderr, flush=True)
