"""Shared test set-up: DDS stays on localhost with a per-run domain, MuJoCo renders headless."""

from __future__ import annotations

import os

# Before anything imports rclpy or mujoco.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# A domain per pytest process, so parallel runs on one machine never see each other.
os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 200)
os.environ.setdefault('MUJOCO_GL', 'egl')

from test.helpers import installed_executable  # noqa: E402,F401

import pytest  # noqa: E402


@pytest.fixture(scope='session')
def ros_env() -> dict[str, str]:
    """Environment for node subprocesses: the test's DDS domain and localhost-only discovery."""
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    return env
