"""rosbag2-compatible MCAP: write and read bags without ROS, through ``rosbags``.

Why ``rosbags`` and not a hand-written container: it writes what ``ros2 bag info/play`` accepts
(``metadata.yaml`` version 9, profile ``ros2``, ``ros2msg`` schemas with their dependencies,
``cdr`` messages, offered QoS per topic in the metadata *and* in each channel's metadata) and it
reads rosbag2 directories and bare ``.mcap`` files alike.  The same serialized bytes flow
through: the recorder stores what DDS delivered, the player publishes what is stored.

Crash safety: rosbags closes a chunk at 1 MiB and only writes the summary on ``close()``.  A
killed recorder must leave every *complete* chunk readable, so :class:`BagWriter` closes chunks
itself at ``chunk_size_bytes`` or after ``flush_interval_s`` and flushes the file after each
chunk; the ``mcap`` stream reader (CRC-validating) then reads everything up to the last
complete chunk.  This uses two members of rosbags' MCAP storage (``chunk``, ``close_chunk``),
pinned by ``rosbags==0.11.9`` and checked at open.

Messages without ROS: :func:`serialize` / :func:`deserialize` use the Jazzy type store, and the
``*_message`` builders make the player's messages (Image, CameraInfo, Odometry, Clock,
TFMessage) from numpy data, so native -> MCAP export needs no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import os
from pathlib import Path
import struct
import time
from types import TracebackType
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import get_typestore, Stores

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import RecorderError, SequenceError
from vslam_weather_ros.frames import base_to_optical, Pose
from vslam_weather_ros.stamps import NS_PER_S, split_ns
from vslam_weather_ros.topics import FRAME_IDS, TOPIC_TYPES, TOPICS
import yaml

IMAGE = 'sensor_msgs/msg/Image'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
ODOMETRY = 'nav_msgs/msg/Odometry'
CLOCK = 'rosgraph_msgs/msg/Clock'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'

#: Types whose first field is a std_msgs/Header (stamp readable without decoding).
HEADER_FIRST = frozenset({IMAGE, CAMERA_INFO, ODOMETRY, 'sensor_msgs/msg/Imu',
                          'geometry_msgs/msg/PoseStamped', 'sensor_msgs/msg/CompressedImage'})

#: Every topic the player publishes, with its type (the lead's table plus both TF topics).
DEFAULT_TOPIC_TYPES: dict[str, str] = {**TOPIC_TYPES, TOPICS.tf: TF_MESSAGE,
                                       TOPICS.tf_static: TF_MESSAGE}
#: Keep-last depth of ``/tf``: tf2's DynamicBroadcasterQoS (and TransformListener) use 100.
TF_DEPTH = 100


# ---------------------------------------------------------------------------------- type store

@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Jazzy message definitions (rosbags ships them; no ROS install needed)."""
    return get_typestore(Stores.ROS2_JAZZY)


def known_type(msgtype: str) -> bool:
    return msgtype in typestore().types


def check_type(msgtype: str, topic: str) -> None:
    """One clear line for a type neither rosbags nor the bag can describe."""
    if not known_type(msgtype):
        raise RecorderError(
            f'topic {topic}: message type {msgtype!r} is unknown (not a ROS 2 Jazzy standard '
            f'type); give a type like sensor_msgs/msg/Image or drop the topic')


def serialize(msg: Any, msgtype: str) -> bytes:
    """CDR bytes as rmw puts them on the wire: zero-padded to a multiple of 4.

    rosbags stops at the last field; DDS pads the payload (e.g. CameraInfo ends in a bool:
    381 -> 384 bytes).  Padding here makes exported bags byte-identical to recorded ones.
    """
    data = bytes(typestore().serialize_cdr(msg, msgtype))
    return data + bytes(-len(data) % 4)


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    return typestore().deserialize_cdr(data, msgtype)


def header_stamp_ns(data: bytes | memoryview) -> int:
    """Stamp of a CDR message whose first field is a Header, read from bytes 4..12.

    CDR starts with a 4-byte encapsulation header; ``builtin_interfaces/Time`` follows as
    int32 sec + uint32 nanosec (little endian for the ``cdr`` profile ROS 2 uses).
    """
    if len(data) < 12:
        raise SequenceError(f'message of {len(data)} bytes is too short for a header stamp')
    little = bytes(data[1:2]) == b'\x01'
    sec, nanosec = struct.unpack_from('<iI' if little else '>iI', data, 4)
    return sec * NS_PER_S + nanosec


# ------------------------------------------------------------------------------------------ QoS

@dataclass(frozen=True)
class QosSpec:
    """The QoS fields a recorder must honour, in plain words (no rclpy needed).

    ``reliability`` is ``reliable`` or ``best_effort``; ``durability`` is ``volatile`` or
    ``transient_local``; ``depth`` is the keep-last depth (0 with ``history='keep_all'``).
    """

    reliability: str = 'reliable'
    durability: str = 'volatile'
    depth: int = 10
    history: str = 'keep_last'

    def __post_init__(self) -> None:
        if self.reliability not in ('reliable', 'best_effort'):
            raise SequenceError(f'QoS reliability {self.reliability!r}: reliable|best_effort')
        if self.durability not in ('volatile', 'transient_local'):
            raise SequenceError(f'QoS durability {self.durability!r}: volatile|transient_local')
        if self.history not in ('keep_last', 'keep_all'):
            raise SequenceError(f'QoS history {self.history!r}: keep_last|keep_all')

    def to_rosbags(self) -> Qos:
        zero = QosTime(0, 0)
        return Qos(
            history=QosHistory[self.history.upper()], depth=int(self.depth),
            reliability=QosReliability[self.reliability.upper()],
            durability=QosDurability[self.durability.upper()],
            deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)

    @classmethod
    def from_rosbags(cls, qos: Qos) -> QosSpec:
        rel = 'best_effort' if qos.reliability == QosReliability.BEST_EFFORT else 'reliable'
        dur = ('transient_local' if qos.durability == QosDurability.TRANSIENT_LOCAL
               else 'volatile')
        hist = 'keep_all' if qos.history == QosHistory.KEEP_ALL else 'keep_last'
        return cls(rel, dur, int(qos.depth), hist)


def player_qos(reliability: str = 'reliable', depth: int = 10) -> dict[str, QosSpec]:
    """Per-topic QoS the player offers (DESIGN.md section 3), for export and the bag source.

    Mirrors ``ros/qos.py`` (which needs rclpy): images, CameraInfo and odometry share the
    configurable profile; ``/clock`` is reliable keep-last 10 like ``ros2 bag play --clock``;
    ``/tf`` is reliable keep-last 100 like tf2's broadcaster; ``/tf_static`` is reliable
    transient-local depth 1 so late joiners get the rig.
    """
    stream = QosSpec(reliability, 'volatile', depth)
    out = {topic: stream for topic in DEFAULT_TOPIC_TYPES}
    out[TOPICS.clock] = QosSpec('reliable', 'volatile', 10)
    out[TOPICS.tf] = QosSpec('reliable', 'volatile', TF_DEPTH)
    out[TOPICS.tf_static] = QosSpec('reliable', 'transient_local', 1)
    return out


# --------------------------------------------------------------------------------------- writer

@dataclass(frozen=True)
class BagOptions:
    """How a bag is written.

    Attributes:
        compression: ``none`` or ``zstd`` (MCAP chunk compression; ``ros2 bag`` reads both).
        chunk_size_bytes: close a chunk past this many uncompressed bytes. Small chunks bound
            what a crash can lose; 1 MiB is rosbags' own default.
        flush_interval_s: close and flush a non-empty chunk at least this often, so a slow
            topic is on disk soon after it arrives (0 disables).
    """

    compression: str = 'none'
    chunk_size_bytes: int = 1 << 20
    flush_interval_s: float = 1.0

    def __post_init__(self) -> None:
        if self.compression not in ('none', 'zstd'):
            raise RecorderError(f'bag compression {self.compression!r}: expected none or zstd')
        if self.chunk_size_bytes < 1024:
            raise RecorderError(f'bag chunk_size_bytes {self.chunk_size_bytes} must be >= 1024')
        if self.flush_interval_s < 0:
            raise RecorderError(f'bag flush_interval_s {self.flush_interval_s} must be >= 0')


class _Output:
    """Context-manager protocol of the writers: a clean exit closes, an exception aborts."""

    def close(self) -> None:
        raise NotImplementedError

    def abort(self) -> None:
        raise NotImplementedError

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class BagWriter(_Output):
    """A rosbag2 MCAP directory being written; refuses to touch an existing path.

    Use as a context manager: a clean exit writes the summary and ``metadata.yaml``; an
    exception leaves the complete chunks (readable with ``mcap``) and re-raises.
    """

    def __init__(self, path: str | os.PathLike[str], *, options: BagOptions = BagOptions(),
                 custom_data: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        self.options = options
        self._custom = dict(custom_data or {})
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._last_flush = time.monotonic()

    # -- lifecycle
    def open(self) -> BagWriter:
        if self.path.exists() or self.path.is_symlink():
            raise RecorderError(f'{self.path} exists already; not overwriting it')
        if not self.path.parent.is_dir():
            raise RecorderError(f'cannot write bag {self.path}: {self.path.parent} is not a '
                                f'directory')
        if not os.access(self.path.parent, os.W_OK):
            raise RecorderError(f'cannot write bag {self.path}: {self.path.parent} is not '
                                f'writable')
        writer = Writer(self.path, version=Writer.VERSION_LATEST,
                        storage_plugin=StoragePlugin.MCAP)
        if self.options.compression == 'zstd':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in self._custom.items():
            writer.set_custom_data(key, value)
        try:
            writer.open()
        except (OSError, Exception) as err:  # rosbags raises WriterError or OSError
            raise RecorderError(f'cannot create bag {self.path}: {err}') from err
        storage = writer.storage
        if not (hasattr(storage, 'close_chunk') and hasattr(storage, 'chunk')):
            writer.abort()
            raise RecorderError('rosbags MCAP storage lacks close_chunk(); pin rosbags==0.11.9')
        self._writer = writer
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and ``metadata.yaml``."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    def abort(self) -> None:
        """Stop without a summary; complete chunks already on disk stay readable."""
        writer, self._writer = self._writer, None
        if writer is not None and writer.storage is not None:
            storage = writer.storage
            if storage.chunk.bio.tell():
                storage.close_chunk()
            writer.abort()

    # -- topics and messages
    def add_topic(self, topic: str, msgtype: str,
                  qos: Sequence[QosSpec] | QosSpec = ()) -> None:
        """Declare a topic before its first message; the offered QoS go into the bag."""
        if self._writer is None:
            raise RecorderError(f'bag {self.path} is not open')
        if topic in self._connections:
            raise RecorderError(f'topic {topic} added twice to bag {self.path}')
        check_type(msgtype, topic)
        profiles = [qos] if isinstance(qos, QosSpec) else list(qos)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore(),
            offered_qos_profiles=[p.to_rosbags() for p in profiles])
        self.counts[topic] = 0

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (until :meth:`close`)."""
        if self._writer is None:
            raise RecorderError(f'bag {self.path} is not open')
        self._writer.set_custom_data(key, value)

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message; chunks close by size and age, then hit the disk."""
        writer = self._writer
        if writer is None:
            raise RecorderError(f'bag {self.path} is not open')
        connection = self._connections.get(topic)
        if connection is None:
            raise RecorderError(f'topic {topic} was not added to bag {self.path}')
        chunks_before = len(writer.storage.chunks)
        writer.write(connection, int(log_time_ns), data)
        self.counts[topic] += 1
        storage = writer.storage
        if storage.chunk.bio.tell() > self.options.chunk_size_bytes:
            storage.close_chunk()
        if len(storage.chunks) != chunks_before:
            self._flush(storage)
        elif self.options.flush_interval_s:
            self.flush_if_due()

    def flush_if_due(self) -> None:
        """Close and flush the pending chunk when it is older than ``flush_interval_s``."""
        writer = self._writer
        if writer is None or not self.options.flush_interval_s:
            return
        if time.monotonic() - self._last_flush >= self.options.flush_interval_s:
            storage = writer.storage
            if storage.chunk.msgs:
                storage.close_chunk()
            self._flush(storage)

    def _flush(self, storage: Any) -> None:
        storage.bio.flush()
        self._last_flush = time.monotonic()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class SplitBagWriter(_Output):
    """A rosbag2 directory split into several ``.mcap`` files, like ``ros2 bag record -b/-d``.

    Part *k* is written as ``<bag>/<name>_<k>/<name>_<k>.mcap`` by a :class:`BagWriter`; when it
    passes ``max_bytes`` or spans ``max_duration_s`` of log time it is closed and its file moved
    to ``<bag>/<name>_<k>.mcap``.  :meth:`close` writes one ``metadata.yaml`` listing every file
    (rosbags and ``ros2 bag`` read multi-file bags).  After a crash the finished parts are
    complete files and the open part is readable up to its last chunk.
    """

    def __init__(self, path: str | os.PathLike[str], *, options: BagOptions = BagOptions(),
                 custom_data: Mapping[str, str] | None = None, max_bytes: int = 0,
                 max_duration_s: float = 0.0) -> None:
        if max_bytes < 0 or max_duration_s < 0:
            raise RecorderError(f'bag split limits must be >= 0 (got {max_bytes} bytes, '
                                f'{max_duration_s} s)')
        self.path = Path(path)
        self.options = options
        self._custom = dict(custom_data or {})
        self._max_bytes = int(max_bytes)
        self._max_ns = int(max_duration_s * NS_PER_S)
        self._topics: dict[str, tuple[str, Sequence[QosSpec] | QosSpec]] = {}
        self._part: BagWriter | None = None
        self._part_start_ns: int | None = None
        self._parts: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}

    def open(self) -> SplitBagWriter:
        if self.path.exists() or self.path.is_symlink():
            raise RecorderError(f'{self.path} exists already; not overwriting it')
        if not self.path.parent.is_dir():
            raise RecorderError(f'cannot write bag {self.path}: {self.path.parent} is not a '
                                f'directory')
        try:
            self.path.mkdir()
        except OSError as err:
            raise RecorderError(f'cannot create bag {self.path}: {err.strerror}') from err
        self._open_part()
        return self

    def __enter__(self) -> SplitBagWriter:
        return self.open()

    def _open_part(self) -> None:
        name = f'{self.path.name}_{len(self._parts)}'
        self._part = BagWriter(self.path / name, options=self.options).open()
        self._part_start_ns = None
        for topic, (msgtype, qos) in self._topics.items():
            self._part.add_topic(topic, msgtype, qos)

    def _close_part(self) -> None:
        part, self._part = self._part, None
        if part is None:
            return
        part.close()
        info = yaml.safe_load((part.path / 'metadata.yaml').read_text())
        info = info['rosbag2_bagfile_information']
        src = part.path / f'{part.path.name}.mcap'
        os.replace(src, self.path / src.name)
        (part.path / 'metadata.yaml').unlink()
        part.path.rmdir()
        self._parts.append(info)

    def add_topic(self, topic: str, msgtype: str,
                  qos: Sequence[QosSpec] | QosSpec = ()) -> None:
        if self._part is None:
            raise RecorderError(f'bag {self.path} is not open')
        self._part.add_topic(topic, msgtype, qos)
        self._topics[topic] = (msgtype, qos)
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def set_custom_data(self, key: str, value: str) -> None:
        self._custom[key] = value

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        part = self._part
        if part is None:
            raise RecorderError(f'bag {self.path} is not open')
        if self._part_start_ns is None:
            self._part_start_ns = int(log_time_ns)
        elif self._due(part, int(log_time_ns)):
            self._close_part()
            self._open_part()
            part = self._part
            assert part is not None
            self._part_start_ns = int(log_time_ns)
        part.write(topic, log_time_ns, data)
        self.counts[topic] += 1

    def _due(self, part: BagWriter, log_time_ns: int) -> bool:
        assert part._writer is not None and self._part_start_ns is not None
        storage = part._writer.storage
        size = storage.bio.tell() + storage.chunk.bio.tell()  # on disk + pending chunk
        return bool((self._max_bytes and size >= self._max_bytes) or
                    (self._max_ns and log_time_ns - self._part_start_ns >= self._max_ns))

    def flush_if_due(self) -> None:
        if self._part is not None:
            self._part.flush_if_due()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Close the open part and write the merged ``metadata.yaml``."""
        if self._part is None:
            return
        self._close_part()
        self._write_metadata()

    def abort(self) -> None:
        part, self._part = self._part, None
        if part is not None:
            part.abort()

    def _write_metadata(self) -> None:
        first = self._parts[0]
        files = [f for info in self._parts for f in info['files']]
        starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files
                  if f['message_count']]
        ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                for f in files if f['message_count']]
        topics: dict[str, dict[str, Any]] = {}
        for info in self._parts:
            for entry in info['topics_with_message_count']:
                name = entry['topic_metadata']['name']
                if name in topics:
                    topics[name]['message_count'] += entry['message_count']
                else:
                    topics[name] = {'topic_metadata': entry['topic_metadata'],
                                    'message_count': entry['message_count']}
        start = min(starts) if starts else first['starting_time']['nanoseconds_since_epoch']
        merged = dict(first)
        merged.update({
            'relative_file_paths': [f['path'] for f in files],
            'files': files,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
            'message_count': sum(f['message_count'] for f in files),
            'topics_with_message_count': list(topics.values()),
            'custom_data': self._custom or None,
        })
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': merged},
                                      default_flow_style=False))
        os.replace(tmp, self.path / 'metadata.yaml')


# --------------------------------------------------------------------------------------- reader

@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    qos: tuple[QosSpec, ...] = ()


@dataclass(frozen=True)
class BagMessage:
    """One stored message: its topic, type, log time (ns) and serialized CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


class BagReader:
    """A rosbag2 directory or a bare ``.mcap`` file, opened for reading.

    Errors from the container (missing metadata, truncated file, bad YAML, unknown storage)
    become one :class:`SequenceError` line naming the path.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._reader = None

    def open(self) -> BagReader:
        if not self.path.exists():
            raise SequenceError(f'bag {self.path} does not exist')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise SequenceError(
                f'bag {self.path} has no metadata.yaml (a killed recording? `export --repair '
                f'{self.path}` copies what is readable into a complete bag)')
        if self.path.is_file() and self.path.suffix != '.mcap':
            raise SequenceError(f'bag {self.path}: expected a rosbag2 directory or a .mcap file')
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as err:  # noqa: BLE001 - rosbags raises many kinds; one line each
            hint = ' (a killed recording has no summary: `export --repair` it)' \
                if self.path.suffix == '.mcap' else ''
            raise SequenceError(f'bag {self.path} is malformed: {_one_line(err)}{hint}') \
                from err
        self._reader = reader
        return self

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()

    @property
    def _r(self) -> Any:
        if self._reader is None:
            raise SequenceError(f'bag {self.path} is not open')
        return self._reader

    @property
    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for conn in self._r.connections:
            qos = tuple(QosSpec.from_rosbags(q) for q in
                        getattr(conn.ext, 'offered_qos_profiles', []) or [])
            prev = out.get(conn.topic)
            count = conn.msgcount + (prev.count if prev else 0)
            out[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count, qos)
        return out

    @property
    def message_count(self) -> int:
        return int(self._r.message_count)

    @property
    def start_ns(self) -> int:
        return int(self._r.start_time)

    @property
    def duration_ns(self) -> int:
        return int(self._r.duration)

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of metadata.yaml, or of the MCAP's ``rosbag2`` metadata record."""
        storage = getattr(self._r, 'storage', None)
        meta = getattr(storage, 'metadata', None)
        custom = getattr(meta, 'custom', None)
        if custom is None and self.path.is_file():
            custom = _mcap_custom_data(self.path)
        return dict(custom or {})

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only some topics, in ``[start, stop)``."""
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._r.connections if wanted is None or c.topic in wanted]
        try:
            for conn, stamp, data in self._r.messages(connections=conns, start=start_ns,
                                                      stop=stop_ns):
                yield BagMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
        except SequenceError:
            raise
        except Exception as err:  # noqa: BLE001
            raise SequenceError(f'bag {self.path} is malformed: {_one_line(err)}') from err


def open_bag(path: str | os.PathLike[str]) -> BagReader:
    return BagReader(path).open()


def is_bag(path: str | os.PathLike[str]) -> bool:
    """A rosbag2 directory (``metadata.yaml``) or a bare ``.mcap`` file."""
    p = Path(path)
    if p.is_file():
        return p.suffix == '.mcap'
    return p.is_dir() and (p / 'metadata.yaml').is_file()


def _mcap_custom_data(path: Path) -> dict[str, str]:
    """rosbag2 writes its metadata.yaml content into an MCAP metadata record too."""
    from mcap.reader import make_reader

    try:
        with open(path, 'rb') as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == 'rosbag2':
                    data = yaml.safe_load(record.metadata.get('serialized_metadata', '')) or {}
                    return dict(data.get('custom_data') or {})
    except Exception:  # noqa: BLE001 - custom data is optional; the messages still read
        return {}
    return {}


def _one_line(err: BaseException) -> str:
    text = ' '.join(str(err).split()) or type(err).__name__
    return text[:300]


# ------------------------------------------------------------------------- messages without ROS

def _time(stamp_ns: int) -> Any:
    sec, nanosec = split_ns(stamp_ns)
    return typestore().types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str) -> Any:
    return typestore().types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)


def image_message(rgb: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """``sensor_msgs/Image`` rgb8 from HxWx3 uint8 RGB (the bytes the player publishes)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise SequenceError(f'image must be HxWx3 uint8, got {rgb.shape} {rgb.dtype}')
    height, width = rgb.shape[:2]
    return typestore().types[IMAGE](
        header=_header(stamp_ns, frame_id), height=height, width=width, encoding='rgb8',
        is_bigendian=0, step=width * 3,
        data=np.ascontiguousarray(rgb).reshape(-1))


def image_rgb(msg: Any) -> np.ndarray:
    """HxWx3 uint8 RGB of a decoded rgb8/bgr8 Image (row padding honoured)."""
    if msg.encoding not in ('rgb8', 'bgr8'):
        raise SequenceError(f'image encoding {msg.encoding!r}: only rgb8/bgr8 are recorded '
                            f'into native folders')
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.asarray(msg.data, dtype=np.uint8)
    if step < width * 3 or raw.size < step * height:
        raise SequenceError(f'image {width}x{height}: step {step} and {raw.size} bytes do not '
                            f'hold the rows')
    pixels = raw[:step * height].reshape(height, step)[:, :width * 3].reshape(height, width, 3)
    return pixels[:, :, ::-1] if msg.encoding == 'bgr8' else pixels


def camera_info_message(rig: StereoRig, camera: str, stamp_ns: int, frame_id: str) -> Any:
    """The CameraInfo of the rectified pair, from the rig: K, R = I, D = 0 (plumb_bob), P."""
    types = typestore().types
    return types[CAMERA_INFO](
        header=_header(stamp_ns, frame_id), height=int(rig.height), width=int(rig.width),
        distortion_model='plumb_bob', d=np.zeros(5), k=np.asarray(rig.K, float).ravel(),
        r=np.eye(3).ravel(), p=np.asarray(rig.P(camera), float).ravel(), binning_x=0,
        binning_y=0, roi=types['sensor_msgs/msg/RegionOfInterest'](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def rig_from_camera_info(left: Any, right: Any) -> StereoRig:
    """The rig a CameraInfo pair describes (baseline from the right P's Tx = -fx * B)."""
    fx, tx = float(right.p[0]), float(right.p[3])
    if fx <= 0 or tx >= 0:
        raise SequenceError(f'right CameraInfo P has fx={fx}, Tx={tx}: not a rectified pair')
    return StereoRig(width=int(left.width), height=int(left.height), fx=float(left.k[0]),
                     fy=float(left.k[4]), cx=float(left.k[2]), cy=float(left.k[5]),
                     baseline_m=-tx / fx)


def _pose_fields(pose: Pose) -> tuple[Any, Any]:
    types = typestore().types
    x, y, z = (float(v) for v in pose.position)
    w, qx, qy, qz = (float(v) for v in pose.quat_wxyz)
    return (types['geometry_msgs/msg/Point'](x=x, y=y, z=z),
            types['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=w))


def odometry_message(T_map_base: Pose, stamp_ns: int, frame_id: str = FRAME_IDS.map,  # noqa: N803
                     child_frame_id: str = FRAME_IDS.base) -> Any:
    """Ground-truth Odometry (zero twist and covariances), as the player publishes it."""
    types = typestore().types
    point, quat = _pose_fields(T_map_base)
    vec = types['geometry_msgs/msg/Vector3']
    return types[ODOMETRY](
        header=_header(stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=types['geometry_msgs/msg/PoseWithCovariance'](
            pose=types['geometry_msgs/msg/Pose'](position=point, orientation=quat),
            covariance=np.zeros(36)),
        twist=types['geometry_msgs/msg/TwistWithCovariance'](
            twist=types['geometry_msgs/msg/Twist'](linear=vec(x=0.0, y=0.0, z=0.0),
                                                   angular=vec(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))


def odometry_pose(msg: Any) -> Pose:
    """``T_<frame_id>_<child_frame_id>`` of a decoded Odometry (quaternion as stored)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    quat = np.array([q.w, q.x, q.y, q.z], dtype=float)
    if not np.all(np.isfinite(quat)) or np.linalg.norm(quat) < 1e-9:
        raise SequenceError(f'odometry orientation {quat.tolist()} is not a rotation')
    return Pose(np.array([p.x, p.y, p.z], dtype=float), quat)


def clock_message(stamp_ns: int) -> Any:
    return typestore().types[CLOCK](clock=_time(stamp_ns))


def _transform_stamped(T_parent_child: Pose, stamp_ns: int, frame_id: str,  # noqa: N803
                       child_frame_id: str) -> Any:
    types = typestore().types
    point, quat = _pose_fields(T_parent_child)
    return types['geometry_msgs/msg/TransformStamped'](
        header=_header(stamp_ns, frame_id), child_frame_id=child_frame_id,
        transform=types['geometry_msgs/msg/Transform'](
            translation=types['geometry_msgs/msg/Vector3'](x=point.x, y=point.y, z=point.z),
            rotation=quat))


def static_tf_message(rig: StereoRig, stamp_ns: int) -> Any:
    """``/tf_static``: base_link -> both optical frames (tf2_msgs is in rosbags' store)."""
    return typestore().types[TF_MESSAGE](transforms=[
        _transform_stamped(base_to_optical(rig.mount_ned(camera)), stamp_ns, FRAME_IDS.base,
                           FRAME_IDS.optical(camera)) for camera in ('left', 'right')])


def tf_message(T_map_base: Pose, stamp_ns: int, frame_id: str = FRAME_IDS.map,  # noqa: N803
               child_frame_id: str = FRAME_IDS.base) -> Any:
    """``/tf``: the ground-truth ``map`` -> ``base_link`` of one frame, as the player sends it."""
    return typestore().types[TF_MESSAGE](
        transforms=[_transform_stamped(T_map_base, stamp_ns, frame_id, child_frame_id)])
