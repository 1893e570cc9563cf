"""``ros2 run vslam_weather_ros player --seq ID``: replay a sequence on its recorded schedule.

A thin adapter: parameters -> :class:`PlayerConfig`; a :class:`FrameSource` (native folder or
bag) -> worker threads decode frames ahead and turn payloads into messages; the main thread
waits for each frame's deadline (``playback.schedule.Pacer``) and publishes it, all topics of a
frame with one stamp.  Services ``~/pause``, ``~/resume``, ``~/step`` (std_srvs/Trigger) are
served by an executor on a background thread, so they answer while the main thread sleeps.
The ground truth also goes out on ``/tf`` (``ros.ground_truth_tf``): a bag's own ``/tf`` as
recorded, else one transform built from each frame's ``/ground_truth/odom``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any, Optional, Sequence

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from vslam_weather_ros import catalog, paths
from vslam_weather_ros.errors import CatalogError, ParameterError
from vslam_weather_ros.frames import Pose
from vslam_weather_ros.nodes.runtime import cli_args, coerce_parameter, run_node, running, say
from vslam_weather_ros.playback.gate import SETTLE_NS, SubscriberGate
from vslam_weather_ros.playback.prefetch import Prefetcher
from vslam_weather_ros.playback.schedule import (LatenessStats, NS_PER_S, Pacer,
                                                 PlaybackOptions, Schedule, Slot)
from vslam_weather_ros.playback.settle import QuietWatch
from vslam_weather_ros.playback.source import (CAMERA_INFO_TYPE, CameraInfoPayload, Channel,
                                               FrameSource, IMAGE_TYPE, ODOMETRY_TYPE,
                                               open_source)
from vslam_weather_ros.ros import messages, qos, static_tf
from vslam_weather_ros.ros.ground_truth_tf import create_tf_publisher
from vslam_weather_ros.topics import TOPICS

TF_TYPE = 'tf2_msgs/msg/TFMessage'

PROG = 'player'
#: Longest wait for the decode-ahead queue to fill before the first frame.
PREROLL_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class PlayerConfig:
    """Every player parameter with its default (``config/player.yaml`` mirrors these).

    Attributes:
        seq: sequence id under the data root (catalog id or any plain folder name).
        path: play this folder or bag instead of ``seq``.
        data_root: where ``seq`` is looked up ('' = $VSLAM_WEATHER_DATA, else XDG data dir).
        rate: speed factor on the recorded schedule; 0 = as fast as possible.
        loop: replay forever; stamps keep increasing by one lap per pass.
        start: skip this many recorded seconds.
        duration: play this many recorded seconds (0 = to the end).
        clock: publish ``/clock`` with each frame's stamp (for ``use_sim_time`` consumers).
        start_paused: wait for ``~/resume`` or ``~/step`` before the first frame.
        qos: ``reliable`` or ``best_effort`` for images, camera info and odometry.
        depth: QoS history depth of those topics.
        wait_for_subscribers: hold the first frame until this many subscribers are matched on
            every stream topic that has any (topics nobody wants do not hold playback) and
            the counts have not changed for 0.5 s (``playback.gate``).
        wait_for_topics: comma-separated topics that must have those subscribers too, even
            while nobody subscribes them yet (a recorder that subscribes after the SLAM node).
        restamp: stamp with the wall clock at publication instead of the recorded stamp.
        publish_tf: the ground truth ``map`` -> ``base_link`` on ``/tf`` too (a bag's recorded
            ``/tf``, else built from the odometry); false publishes no ``/tf`` at all, for a
            SLAM node that broadcasts a transform to ``base_link`` itself.
        settle_topic: after the last frame, wait until this topic (a consumer's output, e.g.
            the SLAM node's odometry) has been quiet for ``settle_quiet`` s, at most
            ``settle_timeout`` s, then exit ('' = exit at once; ``playback.settle``).
        settle_quiet, settle_timeout: seconds, see ``settle_topic``.
        prefetch: frames decoded ahead of publication.
        workers: decoding threads.
    """

    seq: str = ''
    path: str = ''
    data_root: str = ''
    rate: float = 1.0
    loop: bool = False
    start: float = 0.0
    duration: float = 0.0
    clock: bool = False
    start_paused: bool = False
    qos: str = 'reliable'
    depth: int = 10
    wait_for_subscribers: int = 0
    wait_for_topics: str = ''
    restamp: bool = False
    publish_tf: bool = True
    settle_topic: str = ''
    settle_quiet: float = 2.0
    settle_timeout: float = 60.0
    prefetch: int = 8
    workers: int = 2

    def __post_init__(self) -> None:
        if self.seq and self.path:
            raise ParameterError('give either seq (--seq) or path (--path), not both')
        if not self.seq and not self.path:
            raise ParameterError('nothing to play: give --seq ID or --path DIR '
                                 '(or --list to see the sequences)')
        qos.QosSpec.from_strings(self.qos, self.depth)
        for name in ('wait_for_subscribers', 'prefetch', 'workers'):
            minimum = 0 if name == 'wait_for_subscribers' else 1
            if getattr(self, name) < minimum:
                raise ParameterError(f'parameter {name}: {getattr(self, name)} must be '
                                     f'>= {minimum}')
        self.playback  # noqa: B018 - validates rate/start/duration
        if not self.settle_quiet > 0 or self.settle_quiet == float('inf'):
            raise ParameterError(f'parameter settle_quiet: {self.settle_quiet} must be a '
                                 f'finite number > 0')
        if not self.settle_timeout >= 0 or self.settle_timeout == float('inf'):
            raise ParameterError(f'parameter settle_timeout: {self.settle_timeout} must be a '
                                 f'finite number >= 0')
        if self.settle_topic and not self.settle_topic.startswith('/'):
            raise ParameterError(f'parameter settle_topic: {self.settle_topic!r} is not an '
                                 f'absolute topic name')

    @property
    def playback(self) -> PlaybackOptions:
        return PlaybackOptions(rate=float(self.rate), loop=self.loop, start_s=float(self.start),
                               duration_s=float(self.duration), restamp=self.restamp)

    @property
    def qos_spec(self) -> qos.QosSpec:
        return qos.QosSpec.from_strings(self.qos, self.depth)


_FIELD_TYPES = {f.name: type(getattr(PlayerConfig, f.name, f.default))
                for f in fields(PlayerConfig)}


# ------------------------------------------------------------------------------------- CLI

def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from err
    if not value >= 0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'{text!r} must be a finite number >= 0')
    return value


def _count(minimum: int):  # noqa: ANN202 - argparse type factory
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from err
        if value < minimum:
            raise argparse.ArgumentTypeError(f'{text!r} must be >= {minimum}')
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Replay a vslam_weather sequence over ROS 2 on its recorded '
        'schedule. Flags override ROS parameters (--ros-args -p name:=value).')
    what = p.add_mutually_exclusive_group()
    what.add_argument('--seq', metavar='ID', help='sequence id under the data root')
    what.add_argument('--path', metavar='DIR', help='play this sequence folder or bag')
    what.add_argument('--list', action='store_true',
                      help='list the catalog and what is present locally, then exit')
    p.add_argument('--data-root', metavar='DIR', help=f'where --seq looks (default: '
                   f'${paths.ENV_DATA_ROOT}, else $XDG_DATA_HOME/vslam_weather_ros)')
    p.add_argument('--rate', type=_non_negative_float,
                   help='speed factor on the recorded schedule (0 = as fast as possible)')
    p.add_argument('--loop', action='store_const', const=True, help='replay forever')
    p.add_argument('--start', type=_non_negative_float, metavar='S',
                   help='skip S recorded seconds')
    p.add_argument('--duration', type=_non_negative_float, metavar='S',
                   help='play S recorded seconds (0 = to the end)')
    p.add_argument('--clock', action='store_const', const=True, help='publish /clock')
    p.add_argument('--start-paused', action='store_const', const=True,
                   help='wait for ~/resume or ~/step before the first frame')
    p.add_argument('--qos', choices=sorted(qos.RELIABILITIES), help='stream reliability')
    p.add_argument('--depth', type=_count(1), help='QoS history depth')
    p.add_argument('--wait-for-subscribers', type=_count(0), metavar='N',
                   help='hold the first frame until N subscribers are matched (on every '
                   'topic that has any)')
    p.add_argument('--wait-for-topics', metavar='A,B', help='with --wait-for-subscribers: '
                   'these topics must have the subscribers too, even before anyone subscribes '
                   'them (a recorder that starts after the SLAM node)')
    p.add_argument('--restamp', action='store_const', const=True,
                   help='stamp messages with the time of publication')
    p.add_argument('--no-tf', dest='publish_tf', action='store_const', const=False,
                   help='publish no /tf (the ground truth stays on /ground_truth/odom), for a '
                   'SLAM node that broadcasts a transform to base_link itself')
    p.add_argument('--settle-topic', metavar='TOPIC', help='after the last frame, wait until '
                   'TOPIC (e.g. the SLAM output) has been quiet for --settle-quiet s')
    p.add_argument('--settle-quiet', type=_non_negative_float, metavar='S',
                   help='quiet time that ends the settle wait (default 2)')
    p.add_argument('--settle-timeout', type=_non_negative_float, metavar='S',
                   help='longest settle wait after the last frame (default 60)')
    p.add_argument('--prefetch', type=_count(1), metavar='N', help='frames decoded ahead')
    p.add_argument('--workers', type=_count(1), metavar='N', help='decoding threads')
    return p


def cli_overrides(args: argparse.Namespace) -> list[Parameter]:
    """The flags that were given, as parameter overrides (they beat ``--ros-args -p``)."""
    out = []
    for f in fields(PlayerConfig):
        value = getattr(args, f.name, None)
        if value is not None:
            out.append(Parameter(f.name, value=value))
    return out


def list_sequences(root_arg: Optional[str], out: Any = sys.stdout) -> int:
    """``--list``: every catalog id with where it is, then local sequences beyond the catalog."""
    root = paths.data_root(root_arg)
    source = ('--data-root' if root_arg else f'${paths.ENV_DATA_ROOT}'
              if os.environ.get(paths.ENV_DATA_ROOT) else 'XDG default')
    local = paths.list_local(root)
    print(f'data root: {root} ({source}){"" if root.is_dir() else " - does not exist yet"}',
          file=out)
    print(f'{"id":<20} {"world":<8} {"local":<7} path', file=out)
    for spec in catalog.CATALOG:
        found = local.get(spec.id)
        print(f'{spec.id:<20} {spec.world:<8} {found.kind if found else "-":<7} '
              f'{found.path if found else ""}'.rstrip(), file=out)
    extra = [loc for name, loc in local.items() if name not in catalog.CATALOG_IDS]
    for loc in extra:
        print(f'{loc.id:<20} {"custom":<8} {loc.kind:<7} {loc.path}', file=out)
    present = sum(1 for spec in catalog.CATALOG if spec.id in local)
    print(f'{present}/{len(catalog.CATALOG)} catalog sequences present, {len(extra)} others; '
          f'get one with `ros2 run vslam_weather_ros generate --seq ID`', file=out)
    return 0


# ------------------------------------------------------------------------------------ node

@dataclass
class _Prepared:
    """A frame ready to publish: (publisher index, message or serialized bytes) in order."""

    slot: Slot
    outputs: list[tuple[int, Any]]


class PlayerNode(Node):
    """Publishes a FrameSource on its schedule; :meth:`run` is the playback loop."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('player', parameter_overrides=cli_overrides(args))
        self.config = self._read_config()
        self.source = self._open_source()
        try:
            self.schedule = Schedule(self.source.stamps_ns, self.config.playback)
        except BaseException:
            self.source.close()
            raise
        spec = self.config.qos_spec
        kept = [i for i, ch in enumerate(self.source.channels)
                if self.config.publish_tf or ch.topic != TOPICS.tf]
        self._channels = [self.source.channels[i] for i in kept]
        #: source channel index -> ours (a dropped /tf has none)
        self._channel_of = {source: ours for ours, source in enumerate(kept)}
        self._classes = [messages.message_class(ch.type_name) for ch in self._channels]
        self._stream_pubs = [self.create_publisher(cls, ch.topic, self._qos_for(ch, spec))
                             for ch, cls in zip(self._channels, self._classes)]
        self._odom_index, self._tf_index = self._ground_truth_tf_channel()
        self._clock_pub = (self.create_publisher(Clock, TOPICS.clock, qos.clock_qos())
                           if self.config.clock else None)
        self._static_tf_pub = self._static_tf_publisher()  # keeps the latched sample alive
        self._latched_sent: set[int] = set()  # latched channels already out (loop laps)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._pacer = Pacer(time.monotonic_ns(), paused=self.config.start_paused)
        self._steps: list[threading.Event] = []
        self._step_result = ''
        self._finished = False
        self._late = LatenessStats()
        self._frames = 0
        self._messages = 0
        self._first_ns = self._last_ns = 0
        for name, handler in (('pause', self._on_pause), ('resume', self._on_resume),
                              ('step', self._on_step)):
            self.create_service(Trigger, f'~/{name}', handler)
        self._settle_watch: Optional[QuietWatch] = None
        if self.config.settle_topic:
            self._settle_watch = QuietWatch(self.config.settle_quiet, self.config.settle_timeout)
            self._settle_timer = self.create_timer(0.2, self._subscribe_settle_topic)
        for note in getattr(self.source, 'notes', ()):
            self.get_logger().warning(note)

    # -------------------------------------------------------------------------- set-up

    def _read_config(self) -> PlayerConfig:
        values = {}
        for f in fields(PlayerConfig):
            self.declare_parameter(f.name, f.default,
                                   ParameterDescriptor(dynamic_typing=True))
            value = self.get_parameter(f.name).value
            values[f.name] = coerce_parameter(f.name, value, _FIELD_TYPES[f.name])
        return PlayerConfig(**values)

    def _open_source(self) -> FrameSource:
        cfg = self.config
        if cfg.path:
            return open_source(Path(cfg.path).expanduser())
        root = paths.data_root(cfg.data_root or None)
        located = paths.locate(cfg.seq, root)
        if located is None:
            try:
                canonical = catalog.parse_sequence_id(cfg.seq).id  # urban_snow_0 -> urban_snow
            except CatalogError as err:
                raise CatalogError(f'{err}; nothing named {cfg.seq!r} under {root} either') \
                    from err
            located = paths.resolve_sequence(canonical, root)  # or raises where/what/how
        return open_source(located.path, located.kind)

    @staticmethod
    def _qos_for(channel: Channel, spec: qos.QosSpec) -> QoSProfile:
        reliability = channel.reliability or spec.reliability
        if channel.transient_local:
            profile = qos.static_tf_qos()
            profile.reliability = qos.parse_reliability(reliability)
            return profile
        if channel.type_name == TF_TYPE:
            profile = qos.tf_qos()
            profile.reliability = qos.parse_reliability(reliability)
            return profile
        makers = {IMAGE_TYPE: qos.image_qos, CAMERA_INFO_TYPE: qos.camera_info_qos,
                  ODOMETRY_TYPE: qos.odometry_qos}
        return makers.get(channel.type_name, qos.image_qos)(reliability, spec.depth)

    def _ground_truth_tf_channel(self) -> tuple[Optional[int], Optional[int]]:
        """(odometry channel, added /tf channel) when /tf is built from the odometry."""
        if not self.config.publish_tf or any(ch.topic == TOPICS.tf for ch in self._channels):
            return None, None  # off, or the source replays its own recorded /tf
        odom = next((i for i, ch in enumerate(self._channels)
                     if ch.topic == TOPICS.odom and ch.type_name == ODOMETRY_TYPE), None)
        if odom is None:
            return None, None
        publisher = create_tf_publisher(self)
        if publisher is None:
            return None, None
        self._channels.append(Channel(TOPICS.tf, TF_TYPE))
        self._classes.append(publisher.msg_type)
        self._stream_pubs.append(publisher)
        return odom, len(self._channels) - 1

    def _static_tf_publisher(self) -> Optional[Publisher]:
        if self.source.rig is None or any(ch.topic == TOPICS.tf_static for ch in self._channels):
            return None  # no rig, or the source replays its own recorded /tf_static
        first = self.schedule.slot(self.schedule.first).stamp_ns
        stamp = time.time_ns() if self.config.restamp else first
        return static_tf.publish_static_rig_tf(self, self.source.rig, stamp)

    def _subscribe_settle_topic(self) -> None:
        """Timer: subscribe to ``settle_topic`` once its type is in the graph (any type).

        Raw and best effort: only arrival times count, and a best-effort subscription matches
        reliable and best-effort publishers alike.
        """
        topic = self.config.settle_topic
        types = dict(self.get_topic_names_and_types()).get(topic)
        if not types:
            return
        self._settle_timer.cancel()
        watch = self._settle_watch
        assert watch is not None
        try:
            cls = messages.message_class(types[0])
        except ParameterError as err:
            self.get_logger().warning(f'parameter settle_topic: {err}; not watched, so the '
                                      f'settle wait is settle_quiet after the last frame')
            return
        self.create_subscription(cls, topic, lambda _data: watch.note(time.monotonic_ns()),
                                 qos.QosSpec.from_strings('best_effort', 10).profile(), raw=True)

    # -------------------------------------------------------------------------- services

    def _on_pause(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self._lock:
            res.success = self._pacer.pause(time.monotonic_ns())
        res.message = 'paused' if res.success else 'already paused'
        self._wake.set()
        return res

    def _on_resume(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self._lock:
            res.success = self._pacer.resume(time.monotonic_ns())
        res.message = 'resumed' if res.success else 'not paused'
        self._wake.set()
        return res

    def _on_step(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        """Publish one frame while paused; answers once it is out (or after 5 s)."""
        done = threading.Event()
        with self._lock:
            if self._finished or not self._pacer.paused:
                res.success = False
                res.message = 'playback finished' if self._finished else \
                    'not paused; call ~/pause first'
                return res
            self._steps.append(done)
        self._wake.set()
        res.success = done.wait(5.0)
        res.message = self._step_result if res.success else 'no frame ready within 5 s'
        return res

    # -------------------------------------------------------------------------- playback

    def _prepare(self, slot: Slot) -> _Prepared:
        """Worker thread: decode the frame and build its messages with the slot's stamp."""
        frame = self.source.load(slot.index)
        shift_ns = slot.stamp_ns - frame.stamp_ns
        outputs = []
        for source_index, payload in frame.items:
            channel_index = self._channel_of.get(source_index)
            if channel_index is None:
                continue  # a recorded /tf with publish_tf off
            msg = self._encode(channel_index, payload, slot.stamp_ns, shift_ns)
            outputs.append((channel_index, msg))
            if channel_index == self._odom_index:
                outputs.append((self._tf_index, self._tf_from(msg)))
        return _Prepared(slot, outputs)

    def _tf_from(self, odometry: Any) -> Any:
        """The /tf message carrying an odometry message's pose, frames and stamp."""
        if isinstance(odometry, bytes):  # a bag's, published as recorded
            from rclpy.serialization import deserialize_message

            odometry = deserialize_message(odometry, self._classes[self._odom_index])
        return messages.tf_message(messages.odometry_to_pose(odometry),
                                   messages.header_stamp_ns(odometry),
                                   odometry.header.frame_id, odometry.child_frame_id)

    def _encode(self, index: int, payload: Any, stamp_ns: int, shift_ns: int) -> Any:
        channel, cls = self._channels[index], self._classes[index]
        if isinstance(payload, (bytes, bytearray, memoryview)):
            if not shift_ns and not self.config.restamp:
                return bytes(payload)
            from rclpy.serialization import deserialize_message

            msg = deserialize_message(bytes(payload), cls)
            messages.shift_header_stamps(msg, shift_ns)
            return msg
        if channel.type_name == IMAGE_TYPE:
            return messages.image_msg(payload, stamp_ns, channel.frame_id)
        if channel.type_name == CAMERA_INFO_TYPE and isinstance(payload, CameraInfoPayload):
            return messages.camera_info_msg(payload.rig, payload.camera, stamp_ns,
                                            channel.frame_id)
        if channel.type_name == ODOMETRY_TYPE and isinstance(payload, Pose):
            return messages.odometry_msg(payload, stamp_ns, channel.frame_id,
                                         channel.child_frame_id)
        if isinstance(payload, cls):
            return payload
        raise ParameterError(f'{channel.topic}: cannot publish a {type(payload).__name__} '
                             f'as {channel.type_name}')

    def _sleep(self, timeout_ns: int) -> None:
        self._wake.wait(min(timeout_ns, 100_000_000) / NS_PER_S)
        self._wake.clear()

    def _wait_for_subscribers(self) -> bool:
        """Hold playback until :class:`SubscriberGate` opens (counts met and stable)."""
        wanted = self.config.wait_for_subscribers
        if not wanted:
            return True
        topics = [p.topic_name for p in self._stream_pubs]
        required = {t.strip() for t in self.config.wait_for_topics.split(',') if t.strip()}
        if required - set(topics):
            raise ParameterError(f'parameter wait_for_topics: {", ".join(sorted(required))} '
                                 f'not among the published topics {", ".join(topics)}')
        self.get_logger().info(f'waiting for {wanted} subscriber(s) on every subscribed topic '
                               f'of {", ".join(topics)}, then {SETTLE_NS / 1e9:g} s without '
                               f'a change')
        gate = SubscriberGate(wanted, SETTLE_NS)
        while running():
            counts = [p.get_subscription_count() for p in self._stream_pubs]
            present = all(c >= wanted for t, c in zip(topics, counts) if t in required)
            if gate.update(counts, time.monotonic_ns()) and present:
                self.get_logger().info(f'subscribers: {gate.describe(topics)}')
                return True
            self._sleep(20_000_000)
        return False

    def _await_turn(self, slot: Slot) -> Optional[str]:
        """Block until ``slot`` may go: 'paced', 'step', or None on shutdown."""
        while running():
            with self._lock:
                if self._pacer.paused:
                    if self._steps:
                        return 'step'
                    wait_ns = 100_000_000
                else:
                    wait_ns = self._pacer.deadline_ns(slot) - time.monotonic_ns()
                    if wait_ns <= 0:
                        return 'paced'
            self._sleep(wait_ns)
        return None

    def _publish(self, prepared: _Prepared) -> None:
        self._last_ns = time.monotonic_ns()
        if not self._frames:
            self._first_ns = self._last_ns
        stamp_ns = prepared.slot.stamp_ns
        if self.config.restamp:
            stamp_ns = time.time_ns()
        if self._clock_pub is not None:
            self._clock_pub.publish(messages.clock_msg(stamp_ns))
            self._messages += 1
        for index, msg in prepared.outputs:
            if index in self._latched_sent:
                continue  # transient local: DDS keeps the first sample for late joiners
            if self.config.restamp and not isinstance(msg, bytes):
                messages.set_header_stamp(msg, stamp_ns)
            self._stream_pubs[index].publish(msg)
            self._messages += 1
            if self._channels[index].transient_local:
                self._latched_sent.add(index)
        self._frames += 1

    def run(self) -> int:
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        spinner = threading.Thread(target=self._spin, args=(executor,), name='services',
                                   daemon=True)
        spinner.start()
        cfg = self.config
        self.get_logger().info(
            f'playing {self.source.describe()}: frames {self.schedule.first}..'
            f'{self.schedule.stop - 1} at '
            f'{"max rate" if cfg.playback.unlimited else f"{cfg.rate}x"}'
            f'{" looping" if cfg.loop else ""}, qos {cfg.qos_spec.reliability}/'
            f'{cfg.qos_spec.depth}{", paused" if cfg.start_paused else ""}')
        try:
            # Decoding starts before the wait, so the pre-roll overlaps discovery and settling.
            with Prefetcher(self._prepare, iter(self.schedule), workers=cfg.workers,
                            ahead=cfg.prefetch) as frames:
                if not self._wait_for_subscribers():
                    return 0
                self._play(frames)
            self._drain()
            self._settle()
        except KeyboardInterrupt:
            pass
        finally:
            with self._lock:
                self._finished = True
                for done in self._steps:
                    done.set()
            say(self.report())
            executor.shutdown(timeout_sec=1.0)
            spinner.join(timeout=2.0)
        return 0

    def _spin(self, executor: SingleThreadedExecutor) -> None:
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def _play(self, frames: Prefetcher[Slot, _Prepared]) -> None:
        cfg = self.config
        first = True
        frames.wait_ready(min(cfg.prefetch, len(self.schedule)), PREROLL_TIMEOUT_S)
        for slot, prepared in frames:
            if first:
                with self._lock:
                    self._pacer.rebase(slot, time.monotonic_ns())
                first = False
            how = self._await_turn(slot)
            if how is None:
                return
            now = time.monotonic_ns()
            if how == 'paced' and not cfg.playback.unlimited:
                self._late.add(now - self._pacer.deadline_ns(slot))
            self._publish(prepared)
            if how == 'step':
                with self._lock:
                    self._pacer.stepped(slot, time.monotonic_ns())
                    self._step_result = (f'published frame {slot.index} '
                                         f'(stamp {slot.stamp_ns} ns)')
                    self._steps.pop(0).set()

    def _drain(self) -> None:
        """Give reliable subscribers the last frames before the publishers go away."""
        if not running():
            return  # stopped: the subscribers are going away too; don't wait 2 s each
        for pub in self._stream_pubs:
            pub.wait_for_all_acked(Duration(seconds=2))

    def _settle(self) -> None:
        """With ``settle_topic``: stay until the consumer's output has gone quiet."""
        watch = self._settle_watch
        if watch is None or not running():
            return
        watch.playback_ended(time.monotonic_ns())
        while running():
            verdict = watch.verdict(time.monotonic_ns())
            if verdict is not None:
                how = (f'quiet for {self.config.settle_quiet:g} s' if verdict.reason == 'quiet'
                       else f'still busy at the {self.config.settle_timeout:g} s limit')
                self.get_logger().info(
                    f'settled: {self.config.settle_topic} {how}, {verdict.waited_s:.1f} s after '
                    f'the last frame ({verdict.messages} messages since, {watch.total} in all)')
                return
            self._sleep(50_000_000)

    def report(self) -> str:
        """Counts, publication rate (first to last frame) and lateness; the end-of-run line."""
        span_s = (self._last_ns - self._first_ns) / NS_PER_S if self._frames > 1 else 0.0
        fps = (self._frames - 1) / span_s if span_s > 0 else 0.0
        return (f'{PROG}: {self.source.sequence_id}: published {self._frames} frames '
                f'({self._messages} messages) in {span_s:.2f} s ({fps:.1f} frames/s); '
                f'{self._late.summary()}')

    def destroy_node(self) -> None:
        self.source.close()
        super().destroy_node()


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    try:
        rest = cli_args(argv)
    except RuntimeError as err:  # rclpy's UnknownROSArgsError: flags after --ros-args
        parser.error(f'unknown ROS arguments {err}; end --ros-args with -- before player '
                     f'flags')
    args = parser.parse_args(rest)
    if args.list:
        return list_sequences(args.data_root)
    return run_node(lambda _rest: PlayerNode(args), argv, prog=PROG)


if __name__ == '__main__':
    sys.exit(main())
