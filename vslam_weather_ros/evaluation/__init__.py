"""Trajectory evaluation: read estimates and ground truth, associate, score, report.

Plain numpy (no rclpy, no evo): evo is GPL-3 and only serves as the tests' oracle.  The metrics
are defined in :mod:`vslam_weather_ros.evaluation.metrics` and documented in docs/evaluation.md.
"""

from __future__ import annotations

from vslam_weather_ros.evaluation.associate import associate, Association
from vslam_weather_ros.evaluation.metrics import evaluate, EvaluationConfig, EvaluationResult
from vslam_weather_ros.evaluation.trajectory import load_trajectory, Trajectory

__all__ = ['Association', 'associate', 'EvaluationConfig', 'EvaluationResult', 'evaluate',
           'load_trajectory', 'Trajectory']
