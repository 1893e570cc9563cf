"""Which loop closures of a run could be right: the route must come back to an earlier place.

A loop closure is right only where the cameras see again what they saw before.  Our routes
come back to their start in their last frames and nowhere else, so a loop that ORB-SLAM3
detects mid-route is place recognition taking two places that look alike for one (perceptual
aliasing, issue 9), and its correction bends the rest of the trajectory: urban_fog_75 on
2026-12-21 closed one after the second corner in 3 of 3 runs and ended 87 m off, 0.7 m before
it.  Counted per row, such loops say where a world still repeats itself.

The test is on the ground truth alone, and generous: a loop is *false* only when no earlier
position of the route within :attr:`RevisitCriterion.radius_m` of the current one lies at
least :attr:`RevisitCriterion.min_path_gap_m` of driving behind (so the overlap with the last
seconds of driving does not count as a revisit).  Heading is ignored on purpose: a loop seen
from the other direction is rare for forward cameras but not impossible, and calling a right
loop false would hide the real ones.

A merge (:func:`false_merges`) joins two of ORB-SLAM3's maps after a tracking loss; ORB-SLAM3
names the map it merged into, so the test there is whether the two maps have a place in
common: some frame tracked into one within :attr:`RevisitCriterion.radius_m` of some frame
tracked into the other.  No driving gap: the usual right merge is onto the stretch mapped
just before the loss.  Whole maps rather than the merge's frame: what a merge matched is some
keyframe of each map, not the place where it was read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vslam_weather_ros.slam.orbslam3_log import MapEvent, MERGE, NEW_MAP


@dataclass(frozen=True)
class RevisitCriterion:
    """When a frame counts as revisiting an earlier place.

    Attributes:
        radius_m: an earlier position at most this far away (about the depth at which our
            0.52 m stereo baseline still triangulates the points a loop is matched on).
        min_path_gap_m: and at least this much driving before the current frame (straight
            ahead, views 100 m apart share nothing in fog and little in clear air).
    """

    radius_m: float = 25.0
    min_path_gap_m: float = 100.0


def is_revisit(positions_m: np.ndarray, frame: int,
               criterion: RevisitCriterion = RevisitCriterion()) -> bool:
    """Whether ``frame`` of the (N, 3) ground-truth positions is back at an earlier place."""
    pos = np.asarray(positions_m, dtype=float).reshape(-1, 3)
    if not 0 <= frame < len(pos):
        raise ValueError(f'frame {frame} outside the {len(pos)} ground-truth poses')
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    earlier = path <= path[frame] - criterion.min_path_gap_m
    near = np.linalg.norm(pos - pos[frame], axis=1) <= criterion.radius_m
    return bool(np.any(earlier & near))


def false_loops(positions_m: np.ndarray, loop_frames: Sequence[int],
                criterion: RevisitCriterion = RevisitCriterion()) -> list[int]:
    """The frames of ``loop_frames`` that are no revisit (frames past the poses are skipped)."""
    count = len(np.asarray(positions_m).reshape(-1, 3))
    return [int(f) for f in loop_frames
            if 0 <= f < count and not is_revisit(positions_m, int(f), criterion)]


def false_merges(positions_m: np.ndarray, tracked: Sequence[bool], events: Sequence[MapEvent],
                 criterion: RevisitCriterion = RevisitCriterion()) -> list[int]:
    """The frames of the merges in ``events`` that join two maps with no place in common.

    ``tracked[i]``: frame ``i`` was tracked (its pose belongs to the map active then);
    ``events`` in log order.  A merge whose target map is unknown (no ``Change to map`` line,
    e.g. a crash mid-merge) is judged as a loop (:func:`is_revisit`).
    """
    pos = np.asarray(positions_m, dtype=float).reshape(-1, 3)
    count = min(len(pos), len(tracked))
    owner = np.full(count, -1, dtype=np.int64)   # id of the map each frame was tracked into
    merged_into: dict[int, int] = {}

    def root(map_id: int) -> int:
        while map_id in merged_into:
            map_id = merged_into[map_id]
        return map_id

    is_tracked = np.asarray(tracked[:count], dtype=bool)
    active, labelled, unnamed = -1, 0, -2
    out: list[int] = []
    for event in events:
        end = min(max(event.frame, labelled), count)
        owner[labelled:end] = active
        labelled = end
        if event.kind == NEW_MAP:
            if event.map_id is None:  # an id we could not read: a map of its own
                active, unnamed = unnamed, unnamed - 1
            else:
                active = event.map_id
        elif event.kind == MERGE and 0 <= event.frame < count:
            if event.map_id is None:
                if not is_revisit(pos, event.frame, criterion):
                    out.append(event.frame)
                continue
            roots = np.array([root(int(m)) for m in owner[:labelled]], dtype=np.int64)
            ours = pos[:labelled][is_tracked[:labelled] & (roots == root(active))]
            theirs = pos[:labelled][is_tracked[:labelled] & (roots == root(event.map_id))]
            if not _any_within(ours, theirs, criterion.radius_m):
                out.append(event.frame)
            if root(active) != root(event.map_id):
                merged_into[root(active)] = root(event.map_id)
            active = event.map_id
    return out


def _any_within(a: np.ndarray, b: np.ndarray, radius_m: float, chunk: int = 512) -> bool:
    """Whether some point of ``a`` is within ``radius_m`` of some point of ``b``."""
    for start in range(0, len(a), chunk):
        d2 = ((a[start:start + chunk, None, :] - b[None, :, :]) ** 2).sum(axis=-1)
        if d2.size and d2.min() <= radius_m ** 2:
            return True
    return False
