"""The one ``main()`` pattern every node uses (ros2/demos, jazzy).

``rclpy.init`` -> build the node from CLI flags -> spin (or the node's own ``run``) -> on Ctrl-C or
external shutdown leave quietly -> ``destroy_node`` + ``try_shutdown``.  Known errors
(:class:`VslamWeatherError`) become one line on stderr and exit code 1; bad CLI flags exit 2
(argparse); anything else keeps its traceback because it is a bug.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Callable, Protocol, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from vslam_weather_ros.errors import ParameterError, VslamWeatherError


class RunnableNode(Protocol):
    """A node that drives itself (player, sim) instead of being spun; returns its exit code."""

    def run(self) -> int: ...


def cli_args(argv: Sequence[str] | None = None) -> list[str]:
    """Program arguments without ``--ros-args ...`` and without the program name."""
    args = list(sys.argv if argv is None else argv)
    return remove_ros_args(args=args)[1:]


def parse_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    return parser.parse_args(cli_args(argv))


def coerce_parameter(name: str, value: Any, want: type) -> Any:
    """A ROS parameter value as the config field's type, or ParameterError naming it.

    Parameters are declared with dynamic typing (so ``-p rate:=1`` and ``rate:=1.0`` both work);
    this is the one place that decides which values fit a field.
    """
    if want is bool and isinstance(value, bool):
        return value
    if want is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if want is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if want is str and isinstance(value, str):
        return value
    raise ParameterError(f'parameter {name}: {value!r} is not a {want.__name__}')


def fail(prog: str, message: object) -> int:
    print(f'{prog}: error: {message}', file=sys.stderr, flush=True)
    return 1


def run_node(make_node: Callable[[list[str]], Node], argv: Sequence[str] | None = None,
             *, prog: str | None = None) -> int:
    """Run a node built by ``make_node(cli_args)``; returns the process exit code."""
    args = list(sys.argv if argv is None else argv)
    prog = prog or os.path.basename(args[0] if args else 'node')
    rclpy.init(args=args)
    node: Node | None = None
    code = 0
    try:
        node = make_node(remove_ros_args(args=args)[1:])
        run = getattr(node, 'run', None)
        if callable(run):
            code = int(run() or 0)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = getattr(node, 'exit_code', 0) if node is not None else 0
    except VslamWeatherError as err:
        code = fail(prog, err)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
