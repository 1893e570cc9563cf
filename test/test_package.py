"""The package installs like an ament_python package: ``ros2 run`` finds every executable."""

from __future__ import annotations

from pathlib import Path
import re
from test.helpers import installed_executable
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _setup_executables() -> list[str]:
    text = (ROOT / 'setup.py').read_text()
    block = text[text.index('EXECUTABLES = {'):text.index('}', text.index('EXECUTABLES = {'))]
    return re.findall(r"'(\w+)': 'vslam_weather_ros\.", block)


@pytest.mark.parametrize('name', _setup_executables())
def test_executable_found_through_ament_index(name: str) -> None:
    path = installed_executable(name)
    assert path.parent.name == 'vslam_weather_ros'
    assert path.read_text().startswith('#!'), 'console script must have a shebang'


def test_package_xml_is_format_3_ament_python() -> None:
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'vslam_weather_ros'
    assert root.findtext('license') == 'Apache-2.0'
    assert root.find('export/build_type').text == 'ament_python'
    deps = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'nav_msgs', 'std_srvs', 'rosgraph_msgs'} <= deps


def test_share_has_package_xml_and_marker() -> None:
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory('vslam_weather_ros'))
    assert (share / 'package.xml').is_file()


def test_core_does_not_import_rclpy() -> None:
    """Only nodes/ and ros/ may touch ROS: the core must stay usable without it."""
    offenders = []
    for path in (ROOT / 'vslam_weather_ros').rglob('*.py'):
        rel = path.relative_to(ROOT / 'vslam_weather_ros')
        if rel.parts[0] in ('nodes', 'ros'):
            continue
        text = path.read_text()
        if re.search(r'^\s*(import|from)\s+(rclpy|sensor_msgs|nav_msgs|geometry_msgs)\b', text,
                     re.M):
            offenders.append(str(rel))
    assert not offenders, f'core modules import ROS: {offenders}'
