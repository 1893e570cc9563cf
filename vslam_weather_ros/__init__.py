"""vslam_weather_ros: visual-SLAM datasets under controlled weather, on MuJoCo and ROS 2.

The core (catalog, weather, camera, formats, sim, evaluation) imports no ROS; only
``vslam_weather_ros.ros`` and ``vslam_weather_ros.nodes`` do.
"""

__version__ = '0.1.0'
