"""``config/vslam_weather.rviz`` names what the package really publishes, as RViz 2 spells it.

RViz is not installed here (nor in CI), so the file is checked as the YAML RViz reads: every
display class is one of ``rviz_default_plugins`` (Jazzy's plugin names, written out here),
every topic is one the player, the sim or play_with_slam's default SLAM node publishes, with the
reliability they offer, the fixed frame is ``map`` and the view follows ``base_link`` (both on
``/tf`` from the ground truth), and the file is installed with the package.
"""

from __future__ import annotations

from pathlib import Path

from vslam_weather_ros.topics import FRAME_IDS, TOPICS
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'vslam_weather.rviz'
#: Display classes of rviz_default_plugins (plugins_description.xml, jazzy) the file may use.
DISPLAY_CLASSES = {'rviz_default_plugins/Grid', 'rviz_default_plugins/TF',
                   'rviz_default_plugins/Odometry', 'rviz_default_plugins/Image'}
#: What each topic carries: the display class that can show it.
PUBLISHED = {TOPICS.odom: 'rviz_default_plugins/Odometry',
             '/vo/odom': 'rviz_default_plugins/Odometry',  # play_with_slam's slam_odom
             TOPICS.left_image: 'rviz_default_plugins/Image',
             TOPICS.right_image: 'rviz_default_plugins/Image'}


def _config() -> dict:
    return yaml.safe_load(CONFIG.read_text())


def test_displays_are_rviz_classes_on_published_topics() -> None:
    displays = _config()['Visualization Manager']['Displays']
    assert {d['Class'] for d in displays} == DISPLAY_CLASSES
    shown = {}
    for display in displays:
        topic = display.get('Topic')
        if topic is None:
            continue
        assert topic['Value'] in PUBLISHED, topic['Value']
        assert PUBLISHED[topic['Value']] == display['Class'], display['Name']
        # reliable publishers: a Reliable or Best Effort reader matches; volatile like ours
        assert topic['Reliability Policy'] in ('Reliable', 'Best Effort')
        assert topic['Durability Policy'] == 'Volatile'
        shown[topic['Value']] = display['Name']
    assert set(shown) == set(PUBLISHED)


def test_frames_are_the_tf_tree_the_nodes_publish() -> None:
    manager = _config()['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == FRAME_IDS.map
    assert manager['Views']['Current']['Target Frame'] == FRAME_IDS.base


def test_installed_with_the_package() -> None:
    from ament_index_python.packages import get_package_share_directory

    installed = Path(get_package_share_directory('vslam_weather_ros')) / 'config' / CONFIG.name
    assert installed.is_file(), f'{CONFIG.name} not installed: rebuild (colcon build)'
    assert installed.read_bytes() == CONFIG.read_bytes()
