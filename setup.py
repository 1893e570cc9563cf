"""ament_python build: executables go to lib/vslam_weather_ros (setup.cfg) for ``ros2 run``."""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'vslam_weather_ros'

# Each executable is a thin entry point; the work is in the rclpy-free core.
EXECUTABLES = {
    'player': 'vslam_weather_ros.nodes.player:main',
    'sim': 'vslam_weather_ros.nodes.sim:main',
    'recorder': 'vslam_weather_ros.nodes.recorder:main',
    'stereo_vo': 'vslam_weather_ros.nodes.stereo_vo:main',
    'generate': 'vslam_weather_ros.cli.generate:main',
    'export': 'vslam_weather_ros.cli.export:main',
    'evaluate': 'vslam_weather_ros.cli.evaluate:main',
    'sweep': 'vslam_weather_ros.cli.sweep:main',
    # optional ORB-SLAM3 back-end (orbslam3-python, GPL-3, installed separately)
    'orbslam3': 'vslam_weather_ros.nodes.orbslam3:main',
    'vocabulary': 'vslam_weather_ros.cli.vocabulary:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # Read by path at run time (nodes/dds_profile.py, slam/sim3_guard.py): installed as files,
    # never zipped.
    package_data={PACKAGE: ['nodes/fastdds_writers.xml', 'slam/sim3_guard.c']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (os.path.join('share', PACKAGE, 'launch'),
         glob('launch/*.launch.py') + ['launch/launch_common.py']),
        (os.path.join('share', PACKAGE, 'config'), glob('config/*.yaml') + glob('config/*.rviz')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='vslam_weather_ros maintainers',
    maintainer_email='maintainers@vslam-weather.invalid',
    description='Visual-SLAM sequences under controlled weather on MuJoCo and ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
