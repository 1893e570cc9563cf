"""Playback core (no ROS): frame sources, the recorded schedule, and decode-ahead.

The player node (``nodes/player.py``) is a thin adapter over these: it turns source payloads
into messages and publishes them when :class:`~vslam_weather_ros.playback.schedule.Pacer` says.
"""

from vslam_weather_ros.playback.prefetch import Prefetcher
from vslam_weather_ros.playback.schedule import (LatenessStats, Pacer, PlaybackOptions,
                                                 Schedule, Slot)
from vslam_weather_ros.playback.source import (CameraInfoPayload, Channel, FrameSource,
                                               NativeFrameSource, open_source, register_source,
                                               SourceFrame)

__all__ = ['CameraInfoPayload', 'Channel', 'FrameSource', 'LatenessStats', 'NativeFrameSource',
           'Pacer', 'PlaybackOptions', 'Prefetcher', 'Schedule', 'Slot', 'SourceFrame',
           'open_source', 'register_source']
