"""Replay a sequence: ``ros2 launch vslam_weather_ros play.launch.py seq:=urban_fog_50``.

Starts the ``player`` with ``config/player.yaml`` and the arguments below on top.  Topic remaps
let a consumer that expects other names (``/camera/left/image_raw``...) use the stream as is.
``use_sim_time:=true`` also makes the player publish ``/clock`` (the recorded stamps), so nodes
launched beside it with ``use_sim_time`` run on dataset time.  ``shutdown_when_done:=true`` ends
the whole launch (this file's and any including file's nodes) ``settle_s`` seconds after the
player exits: ``ros2 launch`` then stops the other nodes with SIGINT (they finish their files)
and returns, so a CI job ends by itself.
"""

import os
import runpy

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'vslam_weather_ros'


ARGUMENTS = [
    ('seq', 'urban_default', 'sequence id under the data root (ignored when path is set)'),
    ('path', '', 'play this sequence folder or bag instead of seq'),
    ('data_root', '', "data root ('' = $VSLAM_WEATHER_DATA, else the XDG data dir)"),
    ('rate', '1.0', 'speed factor on the recorded schedule (0 = as fast as possible)'),
    ('loop', 'false', 'replay forever'),
    ('use_sim_time', 'false', 'publish /clock from the recorded stamps and use it'),
    ('qos', 'reliable', 'reliable | best_effort for images, camera_info, odometry'),
    ('wait_for_subscribers', '0', 'hold the first frame until the topics have N subscribers'),
    ('wait_for_topics', '', 'comma-separated topics that must have them too (a late recorder)'),
    ('left_image', '/stereo/left/image_raw', 'topic name for the left images'),
    ('right_image', '/stereo/right/image_raw', 'topic name for the right images'),
    ('left_info', '/stereo/left/camera_info', 'topic name for the left CameraInfo'),
    ('right_info', '/stereo/right/camera_info', 'topic name for the right CameraInfo'),
    ('odom', '/ground_truth/odom', 'topic name for the ground-truth odometry'),
    ('publish_tf', 'true', 'the ground truth map -> base_link on /tf too (false when the SLAM '
     'node broadcasts a transform to base_link itself)'),
    ('shutdown_when_done', 'false', 'end the whole launch when the player exits (CI)'),
    ('settle_s', '0.0', 's between the player exiting and the shutdown (consumers finish)'),
    ('settle_topic', '', 'after the last frame the player waits until this topic (the output '
     "of a consumer) has been quiet for settle_quiet s ('' = it exits at once)"),
    ('settle_quiet', '2.0', 's of quiet on settle_topic that end the wait'),
    ('settle_timeout', '60.0', 'the longest the player waits on settle_topic'),
]


def launch_common() -> dict:
    """The rules in ``launch_common.py`` beside this file (installed with it)."""
    return runpy.run_path(os.path.join(os.path.dirname(__file__), 'launch_common.py'))


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    # seq and path are exclusive in the player: path wins when given.
    seq_or_empty = PythonExpression(["'' if '", arg('path'), "' else '", arg('seq'), "'"])
    player = Node(
        package=PACKAGE, executable='player', name='player', output='screen',
        parameters=[
            os.path.join(share, 'config', 'player.yaml'),
            {'seq': ParameterValue(seq_or_empty, value_type=str),
             'path': ParameterValue(arg('path'), value_type=str),
             'data_root': ParameterValue(arg('data_root'), value_type=str),
             'rate': ParameterValue(arg('rate'), value_type=float),
             'loop': ParameterValue(arg('loop'), value_type=bool),
             'clock': ParameterValue(arg('use_sim_time'), value_type=bool),
             'qos': ParameterValue(arg('qos'), value_type=str),
             'wait_for_subscribers': ParameterValue(arg('wait_for_subscribers'),
                                                    value_type=int),
             'wait_for_topics': ParameterValue(arg('wait_for_topics'), value_type=str),
             'publish_tf': ParameterValue(arg('publish_tf'), value_type=bool),
             'settle_topic': ParameterValue(arg('settle_topic'), value_type=str),
             'settle_quiet': ParameterValue(arg('settle_quiet'), value_type=float),
             'settle_timeout': ParameterValue(arg('settle_timeout'), value_type=float)},
        ],
        remappings=[
            ('/stereo/left/image_raw', arg('left_image')),
            ('/stereo/right/image_raw', arg('right_image')),
            ('/stereo/left/camera_info', arg('left_info')),
            ('/stereo/right/camera_info', arg('right_info')),
            ('/ground_truth/odom', arg('odom')),
        ],
    )
    # Any exit ends the launch, a failed one too: a CI job must never hang on a dead player.
    shutdown_after_playback = launch_common()['shutdown_after_exit'](
        player, 'playback finished', settle_s=arg('settle_s'),
        condition=IfCondition(arg('shutdown_when_done')))
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, default, doc in ARGUMENTS] + [player, shutdown_after_playback])
