"""What ORB-SLAM3's log says about its maps, each event dated by the frame being tracked.

ORB-SLAM3 reports its map events only as lines of text: a new map after a tracking loss
(``Creation of new map with id: 7``), a loop closure (``*Loop detected``), a merge of the
active map into an earlier one (``*Merge detected`` ... ``Change to map with id: 1``).  Read
as the run goes (:class:`LogWatcher`, after each frame's answer), they say *when*; a merge's
``Change to map`` line also says *with which map*, which is what tells a merge onto the
stretch just mapped from a merge onto a place 600 m back (terrain_fog_50, 2026-12-21: the
median run merged its map of path 681-728 m into map 1, path 80-122 m; see
:func:`vslam_weather_ros.evaluation.revisits.false_merges`).

Only the lines of a decision count: ``PR: Loop detected with Reffine Sim3`` is one of the three
consecutive confirmations a loop needs, not a loop.

The date is the frame tracked when the parent read the line.  Lines of the tracking thread
(``Creation of new map``) come with the frame that printed them; loop closing runs in its own
thread a few keyframes behind tracking, yet its merges were read at the frame where the
tracked poses jumped into the merged map's frame (2221, 2857 / 2859, 2861 / 2862 in
terrain_fog_50).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

#: Line prefixes (after stripping) of the map events; ORB-SLAM3 1.0 spells the merge
#: ``*Merged detected``, the PyPI build ``*Merge detected``.
NEW_MAP_LINE = 'Creation of new map with id:'
LOOP_LINE = '*Loop detected'
MERGE_LINES = ('*Merge detected', '*Merged detected')
MAP_CHANGE_LINE = 'Change to map with id:'
RESET_LINE = 'Reseting active map'

NEW_MAP, LOOP, MERGE = 'new_map', 'loop', 'merge'


@dataclass(frozen=True)
class MapEvent:
    """One map event of ``kind`` at ``frame``.

    ``map_id``: the new map's id (``new_map``) or the map merged into (``merge``; None until
    its ``Change to map`` line was read).
    """

    frame: int
    kind: str
    map_id: int | None = None

    def as_list(self) -> list:
        return [self.frame, self.kind, self.map_id]

    @classmethod
    def from_list(cls, item: Sequence) -> MapEvent:
        frame, kind, map_id = item
        return cls(int(frame), str(kind), None if map_id is None else int(map_id))


def _map_id(line: str, prefix: str) -> int | None:
    try:
        return int(line[len(prefix):].split()[0])
    except (IndexError, ValueError):
        return None


class MapEventLog:
    """The map events of one run, in log order, fed line by line with the frame to date them."""

    def __init__(self) -> None:
        self.events: list[MapEvent] = []

    def feed(self, lines: Iterable[str], frame: int) -> None:
        for raw in lines:
            line = raw.strip()
            if line.startswith(NEW_MAP_LINE):
                self.events.append(MapEvent(frame, NEW_MAP, _map_id(line, NEW_MAP_LINE)))
            elif line.startswith(LOOP_LINE):
                self.events.append(MapEvent(frame, LOOP))
            elif line.startswith(MERGE_LINES):
                self.events.append(MapEvent(frame, MERGE))
            elif line.startswith(MAP_CHANGE_LINE):
                self._name_merge_target(_map_id(line, MAP_CHANGE_LINE))

    def _name_merge_target(self, map_id: int | None) -> None:
        for i in range(len(self.events) - 1, -1, -1):
            event = self.events[i]
            if event.kind == MERGE and event.map_id is None:
                self.events[i] = MapEvent(event.frame, MERGE, map_id)
                return

    def frames(self, kind: str) -> list[int]:
        return event_frames(self.events, kind)

    @property
    def detections(self) -> int:
        """Loops and merges: the events after which poses already published may jump."""
        return sum(e.kind in (LOOP, MERGE) for e in self.events)


def event_frames(events: Iterable[MapEvent], kind: str) -> list[int]:
    """The frames of the events of ``kind``, in log order."""
    return [e.frame for e in events if e.kind == kind]


def map_events(lines: Iterable[str], frame: int = 0) -> list[MapEvent]:
    """The map events of ``lines``, all dated ``frame``."""
    log = MapEventLog()
    log.feed(lines, frame)
    return log.events


class LogWatcher:
    """New complete lines of ORB-SLAM3's log since the last look, to date its map events.

    ORB-SLAM3 ends its lines with ``endl`` (a flush): a line is in the file by the time the
    frame's answer comes (measured: each ``Fail to track local map!`` of a run of lost frames
    grew the file at its frame, and each new map was read one frame before its first tracked
    pose).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._partial = b''

    def new_lines(self) -> list[str]:
        try:
            with open(self.path, 'rb') as f:
                f.seek(self._offset)
                data = f.read()
        except OSError:
            return []
        self._offset += len(data)
        *lines, self._partial = (self._partial + data).split(b'\n')
        return [ln.decode(errors='replace') for ln in lines]


def log_events(path: Path) -> dict[str, int]:
    """Counts of the map events of a whole log.

    New maps (after the first), ``loops`` (loop and merge detections, as the sweep's rows
    count them), ``merges``, resets, and the degenerate Sim3 samples the guard skipped
    (``sim3_rescues``: each would have ended an unguarded run).
    """
    from vslam_weather_ros.slam.sim3_guard import RESCUE_LINE

    try:
        text = path.read_text(errors='replace')
    except OSError:
        return {'new_maps': 0, 'loops': 0, 'merges': 0, 'resets': 0, 'sim3_rescues': 0}
    events = map_events(text.splitlines())
    merges = sum(e.kind == MERGE for e in events)
    return {'new_maps': max(0, sum(e.kind == NEW_MAP for e in events) - 1),
            'loops': merges + sum(e.kind == LOOP for e in events), 'merges': merges,
            'resets': text.count(RESET_LINE), 'sim3_rescues': text.count(RESCUE_LINE)}
