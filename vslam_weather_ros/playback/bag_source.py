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
package is not installed here (``tf2_msgs`` is not among the PyPI wheels) are skipped with a
note the player logs.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import threading
from typing import Any, Sequence

from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.export import bag_meta
from vslam_weather_ros.formats import bag as bagfmt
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
        try:
            self._setup(topics)
        except BaseException:
            self._reader.close()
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

    def load(self, index: int) -> SourceFrame:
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
