"""Small factories shared by the tests (not fixtures: plain functions are easier to read)."""

from __future__ import annotations

import os
from pathlib import Path


def installed_executable(name: str) -> Path:
    """The executable ``ros2 run vslam_weather_ros <name>`` would start, via the ament index."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix('vslam_weather_ros')) / 'lib' / 'vslam_weather_ros' / name
    assert path.is_file() and os.access(path, os.X_OK), f'{path} is not an installed executable'
    return path
