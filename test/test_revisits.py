"""Telling a loop at a revisit of the route from a false one (issue 9), and dating loops in
ORB-SLAM3's log as it is written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vslam_weather_ros.evaluation.revisits import false_loops, is_revisit, RevisitCriterion
from vslam_weather_ros.slam.orbslam3_runner import log_events, LogWatcher, loop_lines


def square_route(side_m: float = 200.0, step_m: float = 0.5) -> np.ndarray:
    """A closed square driven once, back at its start at the last frame."""
    corners = np.array([[0, 0], [side_m, 0], [side_m, side_m], [0, side_m], [0, 0]], float)
    points = [a + (b - a) * t for a, b in zip(corners, corners[1:])
              for t in np.arange(0.0, 1.0, step_m / side_m)]
    xy = np.vstack([points, corners[-1:]])
    return np.column_stack([xy, np.zeros(len(xy))])


def test_only_the_end_of_a_closed_route_is_a_revisit() -> None:
    route = square_route()
    last = len(route) - 1
    assert is_revisit(route, last) and is_revisit(route, last - 20)  # 10 m before the start
    mid_street = int(0.5 * 400)  # 100 m along the first side
    assert not is_revisit(route, mid_street)
    # right after a corner: the previous side is within 25 m but only metres of driving back
    assert not is_revisit(route, 400 + 10)
    assert false_loops(route, [mid_street, last - 5, last]) == [mid_street]


def test_the_criterion_sets_radius_and_driving_gap() -> None:
    route = square_route(side_m=40.0)  # a small block: its far side is 40 m away
    frame = 3 * 80 + 40            # middle of the fourth side, 20 m from the start
    assert is_revisit(route, frame)                                  # start is within 25 m
    assert not is_revisit(route, frame, RevisitCriterion(radius_m=15.0))
    assert not is_revisit(route, frame, RevisitCriterion(min_path_gap_m=500.0))
    with pytest.raises(ValueError, match='outside the'):
        is_revisit(route, len(route))


def test_log_watcher_returns_each_complete_line_once(tmp_path: Path) -> None:
    log = tmp_path / 'orbslam3.log'
    log.write_text('')
    watcher = LogWatcher(log)
    assert watcher.new_lines() == []
    with open(log, 'a') as f:
        f.write('New Map created with 779 points\n*Loop det')
    assert watcher.new_lines() == ['New Map created with 779 points']
    with open(log, 'a') as f:
        f.write('ected\nLocal Mapping STOP\n')
    lines = watcher.new_lines()
    assert lines == ['*Loop detected', 'Local Mapping STOP'] and loop_lines(lines) == 1
    assert watcher.new_lines() == []
    assert LogWatcher(tmp_path / 'missing.log').new_lines() == []


def test_loop_count_of_the_log_and_of_its_lines_agree(tmp_path: Path) -> None:
    log = tmp_path / 'orbslam3.log'
    log.write_text('*Loop detected\nx\n*Merge detected\nCreation of new map with id: 0\n')
    assert log_events(log)['loops'] == 2 == loop_lines(log.read_text().splitlines())
