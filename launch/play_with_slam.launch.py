"""Player + a SLAM node + recording of its estimate, for any stereo SLAM that speaks ROS 2.

``ros2 launch vslam_weather_ros play_with_slam.launch.py seq:=urban_fog_100`` runs our baseline
``stereo_vo``; another system plugs in by arguments, e.g. ::

    ros2 launch vslam_weather_ros play_with_slam.launch.py seq:=urban_rain_50 \\
        slam_package:=orbslam3_ros2 slam_executable:=stereo slam_name:=orbslam3 \\
        slam_params:=/path/to/orbslam3.yaml slam_odom:=/orbslam3/odom \\
        slam_left_image:=/camera/left slam_right_image:=/camera/right

The ``slam_*_image`` / ``slam_*_info`` arguments are the SLAM node's own input names; they are
remapped onto the player's topics.  The recorder writes ``slam_odom`` (Odometry or PoseStamped)
and the ground truth into the bag ``out``; score it with
``ros2 run vslam_weather_ros evaluate --gt <seq> --est <out> --topic <slam_odom>``.

The launch ends by itself after playback (``shutdown_when_done``), once the SLAM node has worked
off its queue: the player stays until ``slam_odom`` has been quiet for ``slam_quiet_s`` (at most
``slam_settle_s`` after the last frame), then every node is stopped with SIGINT, the recorder
completes its bag and ``ros2 launch`` returns 0 (``shutdown_when_done:=false`` keeps everything
running until Ctrl-C).
"""

import os
import runpy

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'vslam_weather_ros'


def launch_common() -> dict:
    """The rules in ``launch_common.py`` beside this file (installed with it)."""
    return runpy.run_path(os.path.join(os.path.dirname(__file__), 'launch_common.py'))


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    arguments = [
        ('seq', 'urban_default', 'sequence id under the data root'),
        ('path', '', 'play this sequence folder or bag instead of seq'),
        ('data_root', '', "data root ('' = $VSLAM_WEATHER_DATA, else the XDG data dir)"),
        ('rate', '1.0', 'playback speed; lower it when the SLAM cannot keep up'),
        ('use_sim_time', 'false', 'player publishes /clock; SLAM and recorder use it'),
        ('publish_tf', 'true', 'player puts the ground truth map -> base_link on /tf (false '
         'when the SLAM node broadcasts a transform to base_link itself)'),
        ('slam_package', PACKAGE, 'package of the SLAM node'),
        ('slam_executable', 'stereo_vo', 'executable of the SLAM node'),
        ('slam_name', 'stereo_vo', 'node name (the key in its parameter file)'),
        ('slam_params', os.path.join(share, 'config', 'stereo_vo.yaml'),
         'parameter file of the SLAM node'),
        ('slam_left_image', '/stereo/left/image_raw', "the SLAM node's left image input"),
        ('slam_right_image', '/stereo/right/image_raw', "the SLAM node's right image input"),
        ('slam_left_info', '/stereo/left/camera_info', "the SLAM node's left CameraInfo input"),
        ('slam_right_info', '/stereo/right/camera_info',
         "the SLAM node's right CameraInfo input"),
        ('slam_odom', '/vo/odom', "the SLAM node's pose output (Odometry or PoseStamped)"),
        ('slam_startup_timeout', '120.0',
         's the recorder waits for the SLAM node to advertise slam_odom (to learn its type); '
         'large SLAM systems load vocabularies first'),
        ('record', 'true', 'record slam_odom and the ground truth'),
        ('out', 'slam_run', 'bag the recorder writes'),
        ('shutdown_when_done', 'true', 'end the launch once playback is over (CI)'),
        ('slam_settle_s', '60.0',
         's the SLAM node gets at most after the last frame to work off its queue'),
        ('slam_quiet_s', '2.0',
         's without a message on slam_odom after the last frame that end the run sooner'),
    ]
    player = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, 'launch', 'play.launch.py')),
        launch_arguments={'seq': arg('seq'), 'path': arg('path'), 'data_root': arg('data_root'),
                          'rate': arg('rate'), 'use_sim_time': arg('use_sim_time'),
                          'publish_tf': arg('publish_tf'),
                          'wait_for_subscribers': '1',
                          # Neither without the SLAM node (it may load or even train its
                          # vocabulary first) nor without the recorder, which subscribes after it.
                          'wait_for_topics': PythonExpression(
                              ["'/stereo/left/image_raw,/stereo/right/image_raw' + "
                               "(',/ground_truth/odom' if '", arg('record'),
                               "'.lower() == 'true' else '')"]),
                          'shutdown_when_done': arg('shutdown_when_done'),
                          # The player waits for the SLAM output to go quiet; the recorder
                          # takes what DDS delivered when it is stopped.
                          'settle_topic': arg('slam_odom'),
                          'settle_quiet': arg('slam_quiet_s'),
                          'settle_timeout': arg('slam_settle_s'),
                          'settle_s': '0.0'}.items())
    slam = Node(
        package=arg('slam_package'), executable=arg('slam_executable'), name=arg('slam_name'),
        output='screen',
        parameters=[arg('slam_params'),
                    {'use_sim_time': ParameterValue(arg('use_sim_time'), value_type=bool)}],
        remappings=[
            (arg('slam_left_image'), '/stereo/left/image_raw'),
            (arg('slam_right_image'), '/stereo/right/image_raw'),
            (arg('slam_left_info'), '/stereo/left/camera_info'),
            (arg('slam_right_info'), '/stereo/right/camera_info'),
        ],
    )
    recorder = Node(
        package=PACKAGE, executable='recorder', name='recorder', output='screen',
        condition=IfCondition(arg('record')),
        parameters=[
            os.path.join(share, 'config', 'recorder.yaml'),
            {'out': ParameterValue(arg('out'), value_type=str),
             'format': 'mcap',
             'topics': ParameterValue([arg('slam_odom'), ',/ground_truth/odom'],
                                      value_type=str),
             'sequence_id': ParameterValue(arg('seq'), value_type=str),
             # Nothing before the SLAM node's output is seen too: the player waits for the
             # recorder's /ground_truth/odom, which then covers slam_odom.
             'start_together': True,
             'discovery_timeout': ParameterValue(arg('slam_startup_timeout'),
                                                 value_type=float),
             'use_sim_time': ParameterValue(arg('use_sim_time'), value_type=bool)},
        ],
    )
    # The recorder (when recording) and the SLAM node are required: if one dies (a bad out:=, a
    # SLAM that cannot start), the player would wait for it forever.
    recorder_required = launch_common()['shutdown_after_exit'](
        recorder, 'recorder exited', condition=IfCondition(arg('record')))
    slam_required = launch_common()['shutdown_after_exit'](slam, 'SLAM node exited')
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, default, doc in arguments] +
        [slam, slam_required, recorder, recorder_required, player])
