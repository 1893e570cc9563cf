"""Baseline stereo visual odometry (OpenCV), usable offline and from the stereo_vo node."""
