"""``ros2 run vslam_weather_ros recorder --out NAME [--format mcap|native|both] [--topics ...]``.

A thin adapter over :class:`vslam_weather_ros.recording.session.Recorder`: raw subscriptions
(``raw=True``: the bytes DDS delivered, never deserialized here) feed the core, which appends
them to the MCAP and, for native output, decodes images/odometry into the sequence folder.

QoS adapts to the publishers, as ``ros2 bag record`` does: each topic is subscribed once a
publisher is seen, reliable when every publisher is reliable (lossless), best effort otherwise
(a reliable subscription would not match a best-effort publisher), transient-local when every
publisher is; the publishers' offered profiles go into the bag.  ``qos`` forces one reliability
instead.  Publishers that start sending before discovery completes should wait for subscribers
(the player's ``--wait-for-subscribers 1``).

SIGINT/SIGTERM (or ``--duration``, or an rclpy shutdown): the recorder takes what DDS has
delivered already, stops, finishes every queued PNG, writes the MCAP summary and
``metadata.yaml``, then prints one summary line (arrived/written/dropped and why) and exits 0.
Further signals while it finishes are absorbed (``nodes.runtime``); only SIGKILL cuts it short
(see docs/recording_and_export.md for restoring ``metadata.yaml`` then).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import json
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vslam_weather_ros.errors import ParameterError, RecorderError
from vslam_weather_ros.formats.bag import BagOptions, check_type, QosSpec, TF_MESSAGE
from vslam_weather_ros.nodes.runtime import (fail, run_node, running, say, spin_once, STOP,
                                             stop_reason)
from vslam_weather_ros.recording.session import FORMATS, Recorder, RecorderConfig
from vslam_weather_ros.ros import messages
from vslam_weather_ros.topics import TOPIC_TYPES, TOPICS

PROG = 'recorder'
DEFAULT_TOPICS = tuple(TOPIC_TYPES)
#: After a stop, how long to keep taking messages DDS delivered already.
TAKE_DELIVERED_S = 0.5


def default_topic_types() -> dict[str, str | None]:
    """What the player and the sim publish: the stream topics, plus ``/tf`` and ``/tf_static``.

    The TF topics only where ``tf2_msgs`` imports (the subscription needs its type support;
    the PyPI wheels lack it unless ``./scripts/setup`` generated it), like the publishers.
    ``/tf_static``'s offered transient-local QoS is what the bag's metadata gets (see
    ``_subscribe``), as with ``ros2 bag record``, so a replay latches it again.
    """
    types: dict[str, str | None] = dict(TOPIC_TYPES)
    if messages.tf2_msgs_available():
        types[TOPICS.tf] = TF_MESSAGE
        types[TOPICS.tf_static] = TF_MESSAGE
    return types


@dataclass(frozen=True)
class RecorderParams:
    """Every recorder parameter with its default (``config/recorder.yaml`` mirrors these).

    Attributes:
        out: output name (see ``RecorderConfig.out``); required.
        format: ``mcap``, ``native`` or ``both``.
        topics: comma-separated topics, each ``/name`` or ``/name:pkg/msg/Type``; '' = the
            player's topics (stereo images and infos, ground-truth odometry, /clock, and
            /tf and /tf_static where tf2_msgs is installed).
        qos: ``auto`` (adapt to publishers), ``reliable`` or ``best_effort``.
        depth: subscription history depth (a deep queue absorbs disk hiccups).
        compression: MCAP chunk compression ``none`` or ``zstd``.
        chunk_kib: MCAP chunk size; a crash loses at most the pending chunk.
        flush_interval: seconds between forced chunk flushes (slow topics reach the disk).
        png_level, workers: native PNG zlib level and encoder workers. 0 (stored) because a
            live recorder must keep up: ~12 ms per 800x600 image vs ~36 ms at level 1 on this
            machine; ``export --to native`` re-compresses offline (level 1).
        discovery_timeout: seconds to wait for a publisher to learn an undeclared type (and,
            with ``start_together``, for every topic's first publisher).
        start_together: subscribe to no topic before every topic has a publisher (at most
            ``discovery_timeout`` s, then to those that have one).  A player that waits for
            the recorder's subscription on one topic (``--wait-for-topics``) then waits for
            all of them: otherwise a SLAM node the recorder discovers late loses its first
            poses (15 of 45 under load, 2026-12-22), though the player saw every subscriber.
        duration: stop after this many seconds (0 = until SIGINT/SIGTERM).
        sequence_id: written into sequence.yaml / the bag's custom data.
        split_mib, split_duration: new .mcap file past this many MiB / seconds (0 = never).
        backlog_mib: messages waiting for the native writer at most (beyond: dropped, counted).
    """

    out: str = ''
    format: str = 'mcap'
    topics: str = ''
    qos: str = 'auto'
    depth: int = 100
    compression: str = 'none'
    chunk_kib: int = 1024
    flush_interval: float = 1.0
    png_level: int = 0
    workers: int = 2
    discovery_timeout: float = 5.0
    start_together: bool = False
    duration: float = 0.0
    sequence_id: str = ''
    split_mib: int = 0
    split_duration: float = 0.0
    backlog_mib: int = 1024

    def __post_init__(self) -> None:
        if not self.out:
            raise ParameterError('parameter out: give the output name (--out NAME)')
        if self.format not in FORMATS:
            raise ParameterError(f'parameter format: {self.format!r} is not one of '
                                 f'{", ".join(FORMATS)}')
        if self.qos not in ('auto', 'reliable', 'best_effort'):
            raise ParameterError(f'parameter qos: {self.qos!r}: auto, reliable or best_effort')
        for name in ('depth', 'chunk_kib', 'workers', 'backlog_mib'):
            if getattr(self, name) < 1:
                raise ParameterError(f'parameter {name}: {getattr(self, name)} must be >= 1')
        if self.split_mib < 0:
            raise ParameterError(f'parameter split_mib: {self.split_mib} must be >= 0')
        for name in ('flush_interval', 'discovery_timeout', 'duration', 'split_duration'):
            if getattr(self, name) < 0:
                raise ParameterError(f'parameter {name}: {getattr(self, name)} must be >= 0')

    def topic_types(self) -> dict[str, str | None]:
        """Topic -> declared type (None: learn it from the graph)."""
        if not self.topics.strip():
            return default_topic_types()
        out: dict[str, str | None] = {}
        for item in self.topics.split(','):
            item = item.strip()
            if not item:
                continue
            name, _, msgtype = item.partition(':')
            if not name.startswith('/'):
                raise ParameterError(f'parameter topics: {name!r} is not an absolute topic name')
            out[name] = msgtype or TOPIC_TYPES.get(name)
        if not out:
            raise ParameterError('parameter topics: no topic given')
        return out

    def recorder_config(self) -> RecorderConfig:
        return RecorderConfig(
            out=Path(self.out).expanduser(), fmt=self.format,
            bag=BagOptions(compression=self.compression, chunk_size_bytes=self.chunk_kib * 1024,
                           flush_interval_s=self.flush_interval),
            png_level=self.png_level, workers=self.workers, sequence_id=self.sequence_id,
            split_bytes=self.split_mib * 2**20, split_duration_s=self.split_duration,
            native_backlog_bytes=self.backlog_mib * 2**20)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Record the stereo/ground-truth topics to rosbag2 MCAP and/or a '
        'native sequence folder. Flags override ROS parameters (--ros-args -p name:=value).')
    p.add_argument('--out', help='output name (both: NAME = native folder, NAME_bag = bag)')
    p.add_argument('--format', choices=FORMATS)
    p.add_argument('--topics', nargs='+', metavar='TOPIC[:TYPE]',
                   help="topics to record (default: the player's)")
    p.add_argument('--qos', choices=('auto', 'reliable', 'best_effort'))
    p.add_argument('--depth', type=int)
    p.add_argument('--compression', choices=('none', 'zstd'))
    p.add_argument('--chunk-kib', type=int)
    p.add_argument('--flush-interval', type=float, metavar='S')
    p.add_argument('--png-level', type=int)
    p.add_argument('--workers', type=int)
    p.add_argument('--discovery-timeout', type=float, metavar='S')
    p.add_argument('--start-together', action='store_true', default=None,
                   help='subscribe to the topics only once every one has a publisher')
    p.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    p.add_argument('--sequence-id')
    p.add_argument('--split-mib', type=int, metavar='MIB', help='new .mcap file every MIB')
    p.add_argument('--split-duration', type=float, metavar='S', help='new .mcap file every S')
    p.add_argument('--backlog-mib', type=int, metavar='MIB',
                   help='native: most MiB queued for the PNG writer')
    return p


def cli_overrides(argv: Sequence[str]) -> list[Parameter]:
    args = build_parser().parse_args(list(argv))
    out = []
    for f in fields(RecorderParams):
        value = getattr(args, f.name, None)
        if value is None:
            continue
        if f.name == 'topics':
            value = ','.join(value)
        out.append(Parameter(f.name, value=value))
    return out


def _qos_spec(profile: QoSProfile) -> QosSpec:
    return QosSpec(
        'best_effort' if profile.reliability == ReliabilityPolicy.BEST_EFFORT else 'reliable',
        'transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else 'volatile',
        max(int(profile.depth), 0),
        'keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last')


class RecorderNode(Node):
    """Subscribes raw to each topic once its publishers are known; :meth:`run` spins."""

    def __init__(self, argv: Sequence[str]) -> None:
        super().__init__(PROG, parameter_overrides=cli_overrides(argv))
        self.params = self._read_params()
        self._wanted = self.params.topic_types()
        for topic, msgtype in self._wanted.items():
            if msgtype is not None:
                self._check_type(topic, msgtype)
        self.recorder = Recorder(self.params.recorder_config())
        self._subs: dict[str, Any] = {}
        self._holding = self.params.start_together
        self._started = time.monotonic()
        self._log = self.get_logger()
        outs = ', '.join(str(p) for p in self.recorder.outputs)
        self._log.info(f'recording {len(self._wanted)} topics to {outs} '
                       f'(qos {self.params.qos})')
        self.create_timer(0.05, self._discover)
        self._discover()

    def _read_params(self) -> RecorderParams:
        values = {}
        for f in fields(RecorderParams):
            # topics: a comma-separated string or a list (`topics: [/a, /b]` in a params file,
            # as ros2 bag's own parameters take it).
            descriptor = ParameterDescriptor(dynamic_typing=f.name == 'topics')
            try:
                self.declare_parameter(f.name, f.default, descriptor)
            except Exception as err:  # noqa: BLE001 - rclpy's type errors: one line
                raise ParameterError(f'parameter {f.name}: {err}') from err
            values[f.name] = self.get_parameter(f.name).value
        topics = values['topics']
        if isinstance(topics, (list, tuple)) and all(isinstance(t, str) for t in topics):
            values['topics'] = ','.join(topics)
        elif not isinstance(topics, str):
            raise ParameterError(f'parameter topics: {topics!r}: give a comma-separated string '
                                 f'or a list of topic names')
        return RecorderParams(**values)

    @staticmethod
    def _check_type(topic: str, msgtype: str) -> Any:
        check_type(msgtype, topic)
        try:
            return messages.message_class(msgtype)
        except ParameterError as err:
            raise RecorderError(f'topic {topic}: {err}') from err

    def _discover(self) -> None:
        """Subscribe to topics whose publishers appeared; learn undeclared types."""
        graph = None
        ready: dict[str, tuple[str, list[Any]]] = {}
        for topic, msgtype in self._wanted.items():
            if topic in self._subs:
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if msgtype is None:
                graph = graph if graph is not None else dict(self.get_topic_names_and_types())
                types = graph.get(topic)
                if not types:
                    if self._waited() > self.params.discovery_timeout:
                        raise RecorderError(
                            f'topic {topic}: type unknown (not a default topic and no publisher '
                            f'seen in {self.params.discovery_timeout:g} s); give it as '
                            f'{topic}:pkg/msg/Type')
                    continue
                msgtype = self._wanted[topic] = types[0]
            if not pubs and (self.params.qos == 'auto' or self._holding):
                continue
            ready[topic] = (msgtype, pubs)
        if self._holding and not self._release(ready):
            return
        for topic, (msgtype, pubs) in ready.items():
            self._subscribe(topic, msgtype, pubs)

    def _waited(self) -> float:
        return time.monotonic() - self._started

    def _release(self, ready: dict[str, tuple[str, list[Any]]]) -> bool:
        """``start_together``: True once every topic has a publisher, or the wait is over."""
        missing = [t for t in self._wanted if t not in ready]
        if missing and self._waited() <= self.params.discovery_timeout:
            return False
        self._holding = False
        if missing:
            self._log.warning(f'start_together: no publisher on {", ".join(missing)} in '
                              f'{self.params.discovery_timeout:g} s; subscribing to the others '
                              f'now, to those when they appear')
        return True

    def _subscribe(self, topic: str, msgtype: str, pubs: list[Any]) -> None:
        cls = self._check_type(topic, msgtype)
        offered = [_qos_spec(p.qos_profile) for p in pubs]
        if self.params.qos == 'auto':
            reliable = all(q.reliability == 'reliable' for q in offered)
            latched = all(q.durability == 'transient_local' for q in offered)
        else:
            reliable = self.params.qos == 'reliable'
            latched = False
        profile = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.params.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        if not offered:
            offered = [_qos_spec(profile)]
        self.recorder.add_topic(topic, msgtype, offered)
        clock = self.get_clock()
        on_message = self.recorder.on_message

        def callback(data: bytes, topic: str = topic) -> None:
            on_message(topic, data, clock.now().nanoseconds)

        self._subs[topic] = self.create_subscription(cls, topic, callback, profile, raw=True)
        self._log.info(f'subscribed {topic} [{msgtype}] '
                       f'{"reliable" if reliable else "best_effort"}'
                       f'{" transient_local" if latched else ""}')

    def run(self) -> int:
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        deadline = self._started + self.params.duration if self.params.duration else None
        try:
            while running(self.context) and spin_once(executor, self.context, 0.05):
                self.recorder.flush_if_due()
                if deadline is not None and time.monotonic() >= deadline:
                    STOP.request('duration')
            if rclpy.ok(context=self.context):
                self._take_delivered(executor)
        finally:
            executor.remove_node(self)
            code = self._finish()
        return code

    def _take_delivered(self, executor: SingleThreadedExecutor) -> None:
        """Record what DDS has delivered but the executor has not handed over yet (bounded)."""
        end = time.monotonic() + TAKE_DELIVERED_S
        while time.monotonic() < end:
            before = self.recorder.stats.arrived_total
            if not spin_once(executor, self.context, 0.02) or \
                    self.recorder.stats.arrived_total == before:
                return

    def _finish(self) -> int:
        """Close the outputs first, then report: a slow or gone reader cannot cost the data."""
        reason = stop_reason(self.context)
        try:
            stats = self.recorder.close()
        except Exception as err:  # noqa: BLE001 - report, keep what is on disk
            return fail(PROG, f'closing the outputs failed: {err}')
        how = f' (stopped by {reason})' if reason else ''
        say(f'{PROG}: {stats.summary()}{how}')
        say(f'{PROG}: stats {json.dumps(stats.as_dict(), sort_keys=True)}')
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(RecorderNode, argv, prog=PROG)


if __name__ == '__main__':
    sys.exit(main())
