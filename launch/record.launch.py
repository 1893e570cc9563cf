"""Record the stream: ``ros2 launch vslam_weather_ros record.launch.py out:=run1 source:=sim``.

Starts the ``recorder`` (``config/recorder.yaml`` + the arguments below) and, with
``source:=sim`` or ``source:=player``, the node that feeds it (``sim.launch.py`` /
``play.launch.py`` included with ``seq`` and ``use_sim_time``).  ``source:=none`` records
whatever already runs.  Stop with Ctrl-C: the recorder closes the MCAP and the native folder.

The launch also ends by itself: ``settle_s`` after the source exits (a sim with ``max_frames``
or at the route's end, a player at the sequence's end; ``shutdown_when_done:=false`` keeps the
recorder running), and at once when the recorder exits (e.g. it could not create ``out``):
the source would otherwise wait for its subscriber forever.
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

#: ``source:=`` value -> the launch file that starts that publisher.
SOURCES = {'sim': 'sim.launch.py', 'player': 'play.launch.py'}

ARGUMENTS = [
    ('out', 'recording', 'output name (bag folder / native folder)'),
    ('format', 'mcap', 'mcap | native | both'),
    ('topics', '', "comma-separated topics ('' = the player's topics)"),
    ('duration', '0.0', 'stop after this many seconds (0 = until Ctrl-C)'),
    ('sequence_id', '', 'written into sequence.yaml and the bag metadata'),
    ('source', 'none', 'none | sim | player: also start the node that publishes'),
    ('seq', 'urban_default', 'sequence id for source:=sim or source:=player'),
    ('use_sim_time', 'false', 'use /clock (and make the source publish it)'),
    ('max_frames', '0', 'source:=sim: stop after N frames (0 = the whole route)'),
    ('shutdown_when_done', 'true', 'end the launch once the source has finished'),
    ('settle_s', '1.0', 's the recorder gets after the source exits, before the shutdown'),
]


def launch_common() -> dict:
    """The rules in ``launch_common.py`` beside this file (installed with it)."""
    return runpy.run_path(os.path.join(os.path.dirname(__file__), 'launch_common.py'))


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    recorder = Node(
        package=PACKAGE, executable='recorder', name='recorder', output='screen',
        parameters=[
            os.path.join(share, 'config', 'recorder.yaml'),
            {'out': ParameterValue(arg('out'), value_type=str),
             'format': ParameterValue(arg('format'), value_type=str),
             'topics': ParameterValue(arg('topics'), value_type=str),
             'duration': ParameterValue(arg('duration'), value_type=float),
             'sequence_id': ParameterValue(arg('sequence_id'), value_type=str),
             'use_sim_time': ParameterValue(arg('use_sim_time'), value_type=bool)},
        ],
    )
    sources = [
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(share, 'launch', launch_file)),
            launch_arguments={'seq': arg('seq'), 'use_sim_time': arg('use_sim_time'),
                              'wait_for_subscribers': '1',
                              'shutdown_when_done': arg('shutdown_when_done'),
                              'settle_s': arg('settle_s'),
                              **({'max_frames': arg('max_frames')} if kind == 'sim' else {})
                              }.items(),
            condition=IfCondition(PythonExpression(["'", arg('source'), f"' == '{kind}'"])))
        for kind, launch_file in SOURCES.items()
    ]
    # The recorder is required: whatever ends it (a bad out:=, a full disk) ends the launch.
    recorder_required = launch_common()['shutdown_after_exit'](recorder, 'recorder exited')
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, default, doc in ARGUMENTS] + [recorder, recorder_required] + sources)
