"""Telling a loop at a revisit of the route from a false one, and a merge onto a mapped place
from a false one (issue 9); reading and dating ORB-SLAM3's map events in its log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vslam_weather_ros.evaluation.revisits import (false_loops, false_merges, is_revisit,
                                                   RevisitCriterion)
from vslam_weather_ros.slam.orbslam3_log import (log_events, LogWatcher, LOOP, map_events,
                                                 MapEvent, MapEventLog, MERGE, NEW_MAP)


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
    assert lines == ['*Loop detected', 'Local Mapping STOP']
    assert map_events(lines, frame=7) == [MapEvent(7, LOOP)]
    assert watcher.new_lines() == []
    assert LogWatcher(tmp_path / 'missing.log').new_lines() == []


def test_loop_count_of_the_log_and_of_its_lines_agree(tmp_path: Path) -> None:
    log = tmp_path / 'orbslam3.log'
    log.write_text('*Loop detected\nx\n*Merge detected\nCreation of new map with id: 0\n')
    counts = log_events(log)
    events = map_events(log.read_text().splitlines())
    assert counts['loops'] == 2 == sum(e.kind in (LOOP, MERGE) for e in events)
    assert counts['merges'] == 1 and counts['new_maps'] == 0


#: Lines of a real run (terrain_fog_50, 2026-12-21, run 2; "Fail to track" chatter left out).
TERRAIN_FOG_LOG = """Creation of new map with id: 7
Stored map with ID: 6
Creation of new map with last KF id: 298
First KF:298; Map init KF:298
New Map created with 466 points
PR: Loop detected with Reffine Sim3
LM: Reseting current map in Local Mapping...
Creation of new map with id: 8
Stored map with ID: 7
New Map created with 397 points
*Merge detected
Local Mapping STOP
Change to map with id: 1
Local Mapping RELEASE
Merge finished!
"""


def test_map_events_name_new_maps_and_the_map_a_merge_went_into() -> None:
    log = MapEventLog()
    lines = TERRAIN_FOG_LOG.splitlines()
    log.feed(lines[:10], frame=2508)
    log.feed(lines[10:12], frame=2861)   # a merge read before its "Change to map" line
    assert log.events[-1] == MapEvent(2861, MERGE, None)
    log.feed(lines[12:], frame=2862)
    assert log.events == [MapEvent(2508, NEW_MAP, 7), MapEvent(2508, NEW_MAP, 8),
                          MapEvent(2861, MERGE, 1)]  # a confirmation step is no loop
    assert log.detections == 1 and log.frames(MERGE) == [2861]
    assert MapEvent.from_list(log.events[-1].as_list()) == log.events[-1]


def straight_route(length_m: float = 800.0, step_m: float = 0.25) -> np.ndarray:
    x = np.arange(0.0, length_m, step_m)
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def test_a_merge_onto_the_stretch_just_mapped_is_right_onto_a_far_map_false() -> None:
    """Maps 0 (0-100 m) and 1 (150-250 m) with lost frames between; map 2 from 300 m."""
    route = straight_route()                        # 4 frames per metre
    tracked = np.ones(len(route), bool)
    tracked[400:600] = tracked[1000:1200] = False   # the losses before maps 1 and 2
    maps = [MapEvent(0, NEW_MAP, 0), MapEvent(600, NEW_MAP, 1), MapEvent(1200, NEW_MAP, 2)]
    onto_previous = [*maps[:2], MapEvent(700, MERGE, 0)]  # map 1 begins 50 m after map 0..
    assert false_merges(route, tracked, onto_previous) == [700]   # ..: no place in common
    loss_short = tracked.copy()
    loss_short[400:560] = True                      # map 0 now reaches 140 m, 10 m short
    assert false_merges(route, loss_short, onto_previous) == []
    # map 2 merged into map 0 (the route's start, 200 m back): false, however late it is read
    assert false_merges(route, tracked, [*maps, MapEvent(1300, MERGE, 0)]) == [1300]
    # once map 2 went into map 1, map 2's places are map 1's: map 3 (from 325 m) is 12.75 m
    # from map 2's last frame, 32.75 m from map 1's own
    chain = tracked.copy()
    chain[1000:1170] = True
    chain[1250:1300] = False
    later = [MapEvent(1300, NEW_MAP, 3), MapEvent(1320, MERGE, 1)]
    assert false_merges(route, chain, [*maps, MapEvent(1250, MERGE, 1), *later]) == []
    assert false_merges(route, chain, [*maps, *later]) == [1320]
    # a merge whose target was never named is judged as a loop: no revisit on a straight road
    assert false_merges(route, tracked, [*maps, MapEvent(1300, MERGE, None)]) == [1300]
