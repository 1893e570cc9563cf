"""Play rosbag2 MCAP directories and bare ``.mcap`` files: recorded bytes, recorded QoS.

A :class:`~vslam_weather_ros.playback.source.FrameSource` whose payloads are the serialized
messages exactly as stored, so the player publishes them without a decode (unless it must
restamp).  Frames are cut by the left image: frame *i* holds every message whose log time is in
``[t_i, t_{i+1})`` (the first frame also takes what came before it), so each stored message is
published once, in recorded order, together with the images it was recorded with.  The
schedule is the left images' *header* stamps (what the player's ``/clock`` and lateness use);
log times only cut the windows.

``/clock`` is left out (the player publishes its own with ``--clock``, as for native folders);
latched topics (``/tf_static``) are published once, with the first frame.  Topics whose message
package is not installed here are skipped with a note the player logs (``tf2_msgs`` is
installed: on the PyPI wheels ``scripts/setup`` generates it).
"""

from __future__ import annotations

import bisect
import importlib.util
import os
from pathlib import Path
import threading
from typing import Any, Optional, Sequence

from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.export import bag_meta
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.playback import mcap_index
from vslam_weather_ros.playback.source import Channel, SourceFrame
from vslam_weather_ros.topics import TOPICS, Topics


def _installed(msgtype: str) -> bool:
    """Whether the message package exists, without importing it (core stays ROS-free)."""
    return importlib.util.find_spec(msgtype.split('/')[0]) is not None


class BagFrameSource:
    """Frames of a bag, as recorded bytes; :meth:`load` is safe from several threads."""

    def __init__(self, path: Path, *, topics: Topics = TOPICS, **_options: Any) -> None:
        self.path = Path(path)
        self.notes: list[str] = []
        self._lock = threading.Lock()
        self._reader = bagfmt.open_bag(self.path)
        self._fd: Optional[int] = None
        try:
            self._setup(topics)
            self._plan = self._direct_plan()
        except BaseException:
            self.close()
            raise

    def _setup(self, topics: Topics) -> None:
        reader = self._reader
        info = reader.topics
        if topics.left_image not in info:
            raise SequenceError(f'bag {self.path} has no {topics.left_image} topic to cut frames '
                                f'by (has: {", ".join(sorted(info)) or "none"})')
        meta = bag_meta(reader)
        self.sequence_id = meta.sequence_id
        self.rig = meta.rig
        channels: list[Channel] = []
        self._index: dict[str, int] = {}
        self._latched: set[str] = set()
        for name in sorted(info, key=lambda t: (t != topics.left_image, t)):
            topic = info[name]
            if name == topics.clock:
                continue
            if not _installed(topic.msgtype):
                self.notes.append(f'bag topic {name} ({topic.msgtype}) skipped: its message '
                                  f'package is not installed')
                continue
            qos = topic.qos[0] if topic.qos else None
            latched = bool(qos and qos.durability == 'transient_local')
            if latched:
                self._latched.add(name)
            self._index[name] = len(channels)
            channels.append(Channel(name, topic.msgtype,
                                    reliability=qos.reliability if qos else None,
                                    transient_local=latched))
        self.channels = tuple(channels)
        self._cut_ns: list[int] = []
        stamps: list[int] = []
        for m in reader.messages([topics.left_image]):
            stamp = bagfmt.header_stamp_ns(m.data)
            if stamps and stamp <= stamps[-1]:
                raise SequenceError(f'bag {self.path}: {topics.left_image} stamp {stamp} is not '
                                    f'after {stamps[-1]} (frame {len(stamps)})')
            stamps.append(stamp)
            self._cut_ns.append(m.log_time_ns)
        if not stamps:
            raise SequenceError(f'bag {self.path}: {topics.left_image} has no messages')
        self._stamps = stamps

    @property
    def stamps_ns(self) -> Sequence[int]:
        return self._stamps

    def __len__(self) -> int:
        return len(self._stamps)

    def _direct_plan(self) -> Optional[list[list[tuple[int, mcap_index.MessageSpan]]]]:
        """Per frame, ``(channel, byte span)`` of its messages when the file allows ``pread``.

        The same cut as :meth:`_load_via_reader` (which stays the fallback): frame *i* holds
        the messages logged in ``[cut_i, cut_{i+1})``, frame 0 also what came before, latched
        topics only in frame 0 (all of theirs if none falls in frame 0's window).
        """
        file = mcap_index.mcap_file(self.path)
        spans = mcap_index.index_messages(file) if file is not None else None
        if spans is None:
            return None
        plan: list[list[tuple[int, mcap_index.MessageSpan]]] = [[] for _ in self._stamps]
        latched_rest: list[tuple[int, mcap_index.MessageSpan]] = []
        for span in spans:
            channel = self._index.get(span.topic)
            if channel is None:
                continue
            frame = max(0, bisect.bisect_right(self._cut_ns, span.log_time_ns) - 1)
            if span.topic in self._latched and frame != 0:
                latched_rest.append((channel, span))
            else:
                plan[frame].append((channel, span))
        seen = {channel for channel, _ in plan[0]}
        plan[0].extend(item for item in latched_rest if item[0] not in seen)
        self._fd = os.open(file, os.O_RDONLY)
        return plan

    def load(self, index: int) -> SourceFrame:
        if self._plan is None:
            return self._load_via_reader(index)
        fd = self._fd
        if fd is None:
            raise SequenceError(f'bag {self.path} is closed')
        items = tuple((channel, mcap_index.read_span(fd, span))
                      for channel, span in self._plan[index])
        return SourceFrame(index, self._stamps[index], items)

    def _load_via_reader(self, index: int) -> SourceFrame:
        start = None if index == 0 else self._cut_ns[index]
        stop = self._cut_ns[index + 1] if index + 1 < len(self._cut_ns) else None
        items = []
        with self._lock:
            for m in self._reader.messages(self._index, start_ns=start, stop_ns=stop):
                if m.topic in self._latched and index != 0:
                    continue
                items.append((self._index[m.topic], m.data))
        if index == 0 and self._latched:  # latched messages may be stored anywhere
            with self._lock:
                seen = {i for i, _ in items}
                for m in self._reader.messages(self._latched):
                    if self._index[m.topic] not in seen:
                        items.append((self._index[m.topic], m.data))
        return SourceFrame(index, self._stamps[index], tuple(items))

    def describe(self) -> str:
        return (f'bag {self.path} ({len(self)} frames, {len(self.channels)} topics, '
                f'{self.rig.width}x{self.rig.height})')

    def close(self) -> None:
        with self._lock:
            self._reader.close()
            fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)
