"""Find the real ROS 2 Jazzy command-line tools (``ros2``, ``ros2 launch``) for tests, or skip.

The PyPI wheels bring rclpy but not ros2cli/launch/launch_ros, so CI (a fresh clone on the
wheels) has no ``ros2``: tests that need it skip with a reason that says so, and the syntax-tree
checks in ``test_launch_files.py`` cover the launch files there.  Where the tools exist the same
tests run them for real.

Where the tools come from, in order:

1. ``VSLAM_ROS2_TOOLS``: a bash script to source (or a folder holding ``activate``) that puts
   ``ros2`` on ``PATH``, e.g. the venv ``scripts/ros2_tools DIR`` builds outside the checkout
   with ros2cli and launch from their jazzy sources (``export VSLAM_ROS2_TOOLS=DIR/activate``).
   Set but unusable is a test *failure*, not a skip: somebody asked for the tools.
2. ``ros2`` already on ``PATH`` (a real Jazzy install, ``source /opt/ros/jazzy/setup.bash``;
   ``scripts/env.sh`` sources it when present).

Either way ``ros2 launch --help`` must work, or the tests skip.

API (for tests)::

    from test.ros2_tools import require_ros2_cli, ros2_command, run_ros2

    def test_something(ros_env):
        env = require_ros2_cli()        # skips: "real ros2 CLI/launch not installed: ..."
        env.update(ros_env)             # optional: your own DDS domain etc.
        subprocess.run([*ros2_command(), 'launch', 'vslam_weather_ros', 'play.launch.py',
                        'seq:=...'], env=env, ...)
        result = run_ros2('topic', 'list', timeout=30)   # shortcut: CompletedProcess, text

* ``require_ros2_cli() -> dict[str, str]``: a fresh copy of the environment to run ``ros2`` (and
  whatever it starts) with: this process's environment (so the test's ``ROS_DOMAIN_ID`` and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` from conftest carry over) plus what the activate script
  adds, minus the PyPI wheels' bootstrap variables (``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` and the
  ``LD_LIBRARY_PATH`` entries inside this venv), which would stop ``ros2``'s own interpreter and
  the project's executables from setting up their own library path.  Calls ``pytest.skip`` when
  there are no tools.
* ``ros2_command() -> list[str]``: argv prefix for ``ros2`` (absolute path), same skip rule.
* ``run_ros2(*args, timeout=60, env=None) -> subprocess.CompletedProcess[str]``: runs
  ``ros2 <args>`` with ``require_ros2_cli()``'s environment (or ``env``), capturing text output.
* ``ros2_tools_reason() -> str | None``: why the tools are unusable (``None`` when usable),
  e.g. for ``pytest.mark.skipif``-style decisions without skipping.

Results are cached per process: the probe (one ``ros2 launch --help``) costs about a second.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ENV_TOOLS = 'VSLAM_ROS2_TOOLS'
SKIP_PREFIX = 'real ros2 CLI/launch not installed'
_BOOTSTRAP_GUARD = '_ROS_WHEELS_BOOTSTRAP_COMPLETE'


@dataclass(frozen=True)
class Ros2Tools:
    """A usable ``ros2``: its path and the environment to run it in."""

    ros2: str
    env: dict[str, str]


class ToolsUnavailable(Exception):
    """No usable ``ros2``; ``explicit`` when ``VSLAM_ROS2_TOOLS`` asked for one (then fail)."""

    def __init__(self, reason: str, *, explicit: bool) -> None:
        super().__init__(reason)
        self.explicit = explicit


def _without_wheel_bootstrap(env: dict[str, str]) -> dict[str, str]:
    """Drop what this venv's bootstrap added, so children bootstrap their own interpreter."""
    env = dict(env)
    if env.pop(_BOOTSTRAP_GUARD, None) is not None:
        prefix = os.path.realpath(sys.prefix)
        kept = [part for part in env.get('LD_LIBRARY_PATH', '').split(os.pathsep)
                if part and not os.path.realpath(part).startswith(prefix + os.sep)
                and os.path.realpath(part) != prefix]
        if kept:
            env['LD_LIBRARY_PATH'] = os.pathsep.join(kept)
        else:
            env.pop('LD_LIBRARY_PATH', None)
    return env


def _sourced_env(script: Path, base: dict[str, str]) -> dict[str, str]:
    """The environment after ``source script`` in bash, on top of ``base``."""
    result = subprocess.run(
        ['bash', '-c', 'source "$1" >/dev/null 2>&1 || exit 3; env -0', 'activate', str(script)],
        env=base, capture_output=True, timeout=60)
    if result.returncode != 0:
        raise ToolsUnavailable(f'sourcing {ENV_TOOLS}={script} failed (exit {result.returncode})',
                               explicit=True)
    env: dict[str, str] = {}
    for item in result.stdout.split(b'\0'):
        name, sep, value = item.decode(errors='surrogateescape').partition('=')
        if sep and name:
            env[name] = value
    # bash's own bookkeeping would only confuse the children.
    for name in ('_', 'SHLVL', 'OLDPWD', 'PWD'):
        env.pop(name, None)
        if name in base:
            env[name] = base[name]
    return env


def _probe(ros2: str, env: dict[str, str], *, explicit: bool) -> None:
    try:
        result = subprocess.run([ros2, 'launch', '--help'], env=env, capture_output=True,
                                text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ToolsUnavailable(f'`{ros2} launch --help` did not run: {err}',
                               explicit=explicit) from err
    if result.returncode != 0 or 'launch_file' not in result.stdout:
        tail = (result.stderr or result.stdout).strip().splitlines()[-1:] or ['no output']
        raise ToolsUnavailable(f'`{ros2} launch --help` failed (exit {result.returncode}): '
                               f'{tail[0]}', explicit=explicit)


@functools.cache
def _find() -> Ros2Tools | ToolsUnavailable:
    base = _without_wheel_bootstrap(dict(os.environ))
    configured = os.environ.get(ENV_TOOLS)
    try:
        if configured:
            script = Path(configured).expanduser()
            if script.is_dir():
                script = script / 'activate'
            if not script.is_file():
                raise ToolsUnavailable(f'{ENV_TOOLS}={configured}: no such activate script',
                                       explicit=True)
            env = _sourced_env(script, base)
        else:
            env = base
        ros2 = shutil.which('ros2', path=env.get('PATH', ''))
        if ros2 is None:
            where = f'after sourcing {ENV_TOOLS}={configured}' if configured else (
                f'on PATH and {ENV_TOOLS} is unset (source /opt/ros/jazzy/setup.bash, or build '
                f'them with scripts/ros2_tools DIR and export {ENV_TOOLS}=DIR/activate)')
            raise ToolsUnavailable(f'no `ros2` {where}', explicit=bool(configured))
        _probe(ros2, env, explicit=bool(configured))
    except ToolsUnavailable as err:
        return err
    return Ros2Tools(ros2, env)


def ros2_tools_reason() -> str | None:
    """Why the real tools cannot be used here, or ``None`` when they can."""
    found = _find()
    return str(found) if isinstance(found, ToolsUnavailable) else None


def _tools() -> Ros2Tools:
    found = _find()
    if isinstance(found, ToolsUnavailable):
        message = f'{SKIP_PREFIX}: {found}'
        if found.explicit:
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
    return found


def require_ros2_cli() -> dict[str, str]:
    """The environment to run ``ros2`` with (a fresh copy), or skip the test."""
    return dict(_tools().env)


def ros2_command() -> list[str]:
    """``[<absolute path of ros2>]``, the argv prefix of every ``ros2`` call, or skip the test."""
    return [_tools().ros2]


def run_ros2(*args: str, timeout: float = 60,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``ros2 <args>`` with the tools' environment (or ``env``); text output captured."""
    return subprocess.run([*ros2_command(), *args], env=require_ros2_cli() if env is None else env,
                          capture_output=True, text=True, timeout=timeout)
