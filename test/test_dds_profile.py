"""The package's Fast DDS writer profile: loaded only where the user has none, and valid."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from vslam_weather_ros.nodes import dds_profile
from vslam_weather_ros.nodes.dds_profile import PROFILE_PATH, use_package_profile

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_is_used_only_when_nothing_else_is_configured() -> None:
    env: dict[str, str] = {}
    assert use_package_profile(env) == PROFILE_PATH
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(PROFILE_PATH)}
    for name in dds_profile.PROFILE_VARIABLES:  # the user's own profile file wins
        env = {name: '/etc/my_dds.xml'}
        assert use_package_profile(env) is None and env == {name: '/etc/my_dds.xml'}
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_package_profile(env) is None and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_dynamic_cpp'}
    assert use_package_profile(env) == PROFILE_PATH


def test_profile_sets_a_short_default_writer_heartbeat() -> None:
    root = ET.parse(PROFILE_PATH).getroot()
    writers = root.findall('p:data_writer', NS)
    assert len(writers) == 1 and writers[0].get('is_default_profile') == 'true'
    period = writers[0].find('p:times/p:heartbeatPeriod', NS)
    seconds = int(period.find('p:sec', NS).text) + int(period.find('p:nanosec', NS).text) * 1e-9
    assert 0.01 <= seconds <= 0.1, seconds


def _participant_output(profile) -> str:
    """stdout + stderr of a process that makes a participant (Fast DDS logs to stdout)."""
    code = ('import rclpy; from std_msgs.msg import String; rclpy.init(); '
            'n = rclpy.create_node("dds_profile_check"); n.create_publisher(String, "x", 10); '
            'n.destroy_node(); rclpy.shutdown(); print("made")')
    env = {**os.environ, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)}
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and 'made' in done.stdout, done.stderr
    return done.stdout + done.stderr


def test_fast_dds_parses_the_profile_without_errors(tmp_path) -> None:
    """A real participant and reliable writer with the file loaded: no XMLPARSER error
    (and the same check sees one in a broken copy)."""
    assert 'XMLPARSER' not in _participant_output(PROFILE_PATH)
    broken = tmp_path / 'broken.xml'
    broken.write_text(PROFILE_PATH.read_text().replace('<sec>0</sec>', '<sec>soon</sec>'))
    assert 'XMLPARSER' in _participant_output(broken)
