"""Live simulation: ``ros2 launch vslam_weather_ros sim.launch.py seq:=terrain_fog_75``.

Starts the ``sim`` node (MuJoCo world + weather, the paper's route) with ``config/sim.yaml``
and the arguments below on top.  ``use_sim_time:=true`` runs the simulation as fast as it can,
publishing ``/clock``; consumers launched with ``use_sim_time`` then follow simulated time.
``shutdown_when_done:=true`` ends the whole launch ``settle_s`` after the sim exits (a finite
``max_frames`` or the route's end; ``loop`` never ends), as ``play.launch.py`` does.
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
    ('seq', 'urban_default', 'catalog id: world + weather'),
    ('seed', '0', 'world seed'),
    ('width', '800', 'image width (intrinsics scale with it)'),
    ('height', '600', 'image height'),
    ('rate_hz', '30.0', 'captures per second of simulated time'),
    ('max_frames', '0', 'stop after N frames (0 = the whole route)'),
    ('loop', 'false', 'drive the route again at its end'),
    ('use_sim_time', 'false', 'run as fast as possible and publish /clock'),
    ('qos', 'reliable', 'reliable | best_effort for images, camera_info, odometry'),
    ('wait_for_subscribers', '0', 'hold the first frame until N subscribers'),
    ('left_image', '/stereo/left/image_raw', 'topic name for the left images'),
    ('right_image', '/stereo/right/image_raw', 'topic name for the right images'),
    ('left_info', '/stereo/left/camera_info', 'topic name for the left CameraInfo'),
    ('right_info', '/stereo/right/camera_info', 'topic name for the right CameraInfo'),
    ('odom', '/ground_truth/odom', 'topic name for the ground-truth odometry'),
    ('publish_tf', 'true', 'the ground truth map -> base_link on /tf too (false when the SLAM '
     'node broadcasts a transform to base_link itself)'),
    ('shutdown_when_done', 'false', 'end the whole launch when the sim exits (CI)'),
    ('settle_s', '0.0', 's between the sim exiting and the shutdown (consumers finish)'),
]


def launch_common() -> dict:
    """The rules in ``launch_common.py`` beside this file (installed with it)."""
    return runpy.run_path(os.path.join(os.path.dirname(__file__), 'launch_common.py'))


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    realtime = PythonExpression(["'", arg('use_sim_time'), "'.lower() not in ('true', '1')"])
    sim = Node(
        package=PACKAGE, executable='sim', name='sim', output='screen',
        parameters=[
            os.path.join(share, 'config', 'sim.yaml'),
            {'seq': ParameterValue(arg('seq'), value_type=str),
             'seed': ParameterValue(arg('seed'), value_type=int),
             'width': ParameterValue(arg('width'), value_type=int),
             'height': ParameterValue(arg('height'), value_type=int),
             'rate_hz': ParameterValue(arg('rate_hz'), value_type=float),
             'max_frames': ParameterValue(arg('max_frames'), value_type=int),
             'loop': ParameterValue(arg('loop'), value_type=bool),
             'realtime': ParameterValue(realtime, value_type=bool),
             'clock': ParameterValue(arg('use_sim_time'), value_type=bool),
             'qos': ParameterValue(arg('qos'), value_type=str),
             'wait_for_subscribers': ParameterValue(arg('wait_for_subscribers'),
                                                    value_type=int),
             'publish_tf': ParameterValue(arg('publish_tf'), value_type=bool)},
        ],
        remappings=[
            ('/stereo/left/image_raw', arg('left_image')),
            ('/stereo/right/image_raw', arg('right_image')),
            ('/stereo/left/camera_info', arg('left_info')),
            ('/stereo/right/camera_info', arg('right_info')),
            ('/ground_truth/odom', arg('odom')),
        ],
    )
    shutdown_after_route = launch_common()['shutdown_after_exit'](
        sim, 'simulation finished', settle_s=arg('settle_s'),
        condition=IfCondition(arg('shutdown_when_done')))
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, default, doc in ARGUMENTS] + [sim, shutdown_after_route])
