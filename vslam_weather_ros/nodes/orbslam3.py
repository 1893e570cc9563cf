"""``ros2 run vslam_weather_ros orbslam3``: the real ORB-SLAM3 (stereo) as a ROS 2 node.

Subscribes ``/stereo/{left,right}/image_raw`` + ``camera_info`` (the rig from the wire, as
``stereo_vo``), pairs images by identical stamp and feeds them to ORB-SLAM3 in a child process
(:class:`vslam_weather_ros.slam.orbslam3_runner.Orbslam3Process`); publishes
``nav_msgs/Odometry`` ``map`` -> ``base_link`` on ``/orbslam3/odom`` for every tracked frame
and logs each tracking-state change.  A crash or hang of ORB-SLAM3 is logged as a tracking
failure with the frame where it happened; the node stays up (publishing nothing more), so a
launch or a sweep records the failure instead of losing the run.

Every frame is tracked when ORB-SLAM3 keeps up on average: the subscription callbacks only
pair the images (grey) and queue them; one worker thread feeds ORB-SLAM3 in stamp order.  The
queue holds ``queue_size`` pairs (ORB-SLAM3's start-up, keyframe and local-BA spikes); beyond
that the oldest pair is dropped, logged (throttled) and counted in the end line.  Stopping
(SIGINT/SIGTERM, repeated or not, or an rclpy shutdown; :mod:`.runtime`) lets the frame in
progress finish, kills ORB-SLAM3 if it does not answer within ``STOP_GRACE_S``, reaps it on
every path (and the child dies with us even on SIGKILL), then prints the end line with
:func:`~vslam_weather_ros.nodes.runtime.say`: pairs tracked, poses, pairs dropped, pairs left
unprocessed at the stop.

``--path DIR`` / ``--seq ID`` run offline instead (no DDS): the whole sequence through the same
child process, then a summary and ``--tum`` (``map`` -> ``base_link``) and/or ``--camera-tum``
(left camera ``T_w_c``, ORB-SLAM3's ``CameraTrajectory.txt`` convention).

ORB-SLAM3 is the optional GPL-3 ``orbslam3-python`` (``./scripts/setup --with-orbslam3``); the
vocabulary is ``--vocabulary FILE`` (an official ``ORBvoc.txt``) or the one ``vocabulary``
builds and caches.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import json
from pathlib import Path
import sys
import threading
from typing import Callable, Optional, Sequence

import numpy as np

from vslam_weather_ros.errors import ParameterError, VslamWeatherError
from vslam_weather_ros.stamps import ns_to_seconds_text
from vslam_weather_ros.topics import FRAME_IDS

PROG = 'orbslam3'
ODOM_TOPIC = '/orbslam3/odom'
#: How long a stop waits for the frame in progress before the child is killed.
STOP_GRACE_S = 2.0


@dataclass(frozen=True)
class Orbslam3NodeConfig:
    """Node parameters (``config/orbslam3.yaml`` mirrors them)."""

    vocabulary: str = ''
    tum_path: str = ''
    frame_id: str = FRAME_IDS.map
    child_frame_id: str = FRAME_IDS.base
    qos: str = 'reliable'
    depth: int = 30
    max_pending: int = 30
    queue_size: int = 90
    frame_timeout_s: float = 60.0
    log_path: str = ''
    loop_closing: bool = True
    sim3_guard: bool = True

    def __post_init__(self) -> None:
        if min(self.max_pending, self.depth, self.queue_size) < 1:
            raise ParameterError('parameters depth, max_pending and queue_size must be >= 1')
        if self.frame_timeout_s <= 0:
            raise ParameterError(f'parameter frame_timeout_s: {self.frame_timeout_s} must be > 0')
        if not self.frame_id or not self.child_frame_id:
            raise ParameterError('parameters frame_id and child_frame_id must not be empty')


def build_parser() -> argparse.ArgumentParser:
    from vslam_weather_ros.cli.vocabulary import add_training_arguments

    p = argparse.ArgumentParser(
        prog=PROG, description='ORB-SLAM3 stereo (optional, GPL-3): stereo images in, '
        f'nav_msgs/Odometry on {ODOM_TOPIC} out; or offline over a sequence folder.')
    p.add_argument('--vocabulary', metavar='FILE',
                   help='DBoW2 text vocabulary (ORBvoc.txt); default: ours, built and cached')
    p.add_argument('--tum', dest='tum_path', metavar='FILE',
                   help='also write the map->base_link trajectory as TUM (must not exist)')
    p.add_argument('--log', dest='log_path', metavar='FILE',
                   help="keep ORB-SLAM3's own output in FILE")
    p.add_argument('--frame-timeout', dest='frame_timeout_s', type=float, metavar='S',
                   help='a frame unanswered this long is a hang (default 60)')
    p.add_argument('--no-loop-closing', dest='loop_closing', action='store_false',
                   help="switch ORB-SLAM3's loop closing off (loopClosing: 0)")
    p.add_argument('--no-sim3-guard', dest='sim3_guard', action='store_false',
                   help='run ORB-SLAM3 without the guard that skips the degenerate Sim3 samples '
                   'it aborts on (SO3::exp failed, upstream ORB_SLAM3 #608)')
    off = p.add_argument_group('offline mode', 'run a native sequence without DDS')
    src = off.add_mutually_exclusive_group()
    src.add_argument('--path', metavar='DIR', help='native sequence folder')
    src.add_argument('--seq', metavar='ID', help='sequence id under the data root')
    off.add_argument('--data-root', metavar='DIR', help='where --seq looks')
    off.add_argument('--max-frames', type=int, metavar='N', help='only the first N pairs')
    off.add_argument('--camera-tum', metavar='FILE',
                     help="also write the left camera's T_w_c (CameraTrajectory.txt style)")
    off.add_argument('--json', metavar='FILE', help='write the run statistics as JSON')
    add_training_arguments(p)
    return p


def _vocabulary(args: argparse.Namespace, say: object = None) -> Path:
    from vslam_weather_ros.cli.vocabulary import params_from_args
    from vslam_weather_ros.slam.vocabulary import resolve_vocabulary

    return resolve_vocabulary(getattr(args, 'vocabulary', None) or None,
                              params_from_args(args), progress=say)


def _train_ignoring_ctrl_c(params: object) -> None:
    """The training child: the group's Ctrl-C is its parent's business (no traceback here)."""
    import signal

    from vslam_weather_ros.slam.vocabulary import ensure_vocabulary

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ensure_vocabulary(params)  # type: ignore[arg-type]


def _vocabulary_unless_stopped(args: argparse.Namespace, say: Callable[[str], None]
                               ) -> Optional[Path]:
    """:func:`_vocabulary`, training in a child process that a stop request ends at once.

    Training happens in the node when no vocabulary is cached for the current worlds (30 s
    or more); waited for in the main thread, it left ``ros2 launch``'s SIGINT unanswered until
    its SIGKILL.  A child (not a thread: MuJoCo's EGL context crashed the interpreter's exit)
    is killed on a stop; it writes the cache via a temporary name, so nothing half-built is
    left.  Returns None when stopped.
    """
    import multiprocessing

    from vslam_weather_ros.cli.vocabulary import params_from_args
    from vslam_weather_ros.nodes.runtime import running, SPIN_STEP_S
    from vslam_weather_ros.slam.vocabulary import cache_dir

    params = params_from_args(args)
    if getattr(args, 'vocabulary', None) or (cache_dir() / params.cache_name()).is_file():
        return _vocabulary(args, say)  # a user's file (checked) or the cached one: quick
    say(f'no cached vocabulary {params.cache_name()}: training it (once per world version)')
    child = multiprocessing.get_context('spawn').Process(
        target=_train_ignoring_ctrl_c, args=(params,), name='vocabulary', daemon=True)
    child.start()
    while child.is_alive():
        if not running():
            child.kill()
            child.join()
            return None
        child.join(SPIN_STEP_S)
    if child.exitcode != 0:
        raise ParameterError(f'training the vocabulary failed (exit code {child.exitcode}); '
                             f'try `vocabulary` on its own, or give --vocabulary FILE')
    return _vocabulary(args, say)


def _refuse_existing(*paths: Optional[str]) -> None:
    for path in paths:
        if path and Path(path).exists():
            raise ParameterError(f'{path} exists; refusing to overwrite a trajectory')


def run_offline(args: argparse.Namespace) -> int:
    """``--path``/``--seq``: the sequence through ORB-SLAM3's child process, then a summary."""
    from vslam_weather_ros.evaluation.trajectory import Trajectory, write_tum
    from vslam_weather_ros.paths import data_root, resolve_sequence
    from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available, run_sequence

    try:
        if args.max_frames is not None and args.max_frames < 1:
            raise ParameterError(f'--max-frames {args.max_frames}: must be >= 1')
        _refuse_existing(args.tum_path, args.camera_tum, args.json)
        why = orbslam3_available()
        if why:
            raise ParameterError(why)
        path = args.path
        if args.seq is not None:
            located = resolve_sequence(args.seq, data_root(args.data_root))
            if located.kind != 'native':
                raise ParameterError(f'{located.path}: offline mode needs a native sequence '
                                     f'folder (convert the bag with `export --to native`)')
            path = str(located.path)
        vocab = _vocabulary(args, lambda m: print(f'{PROG}: {m}', file=sys.stderr, flush=True))
        run, rig = run_sequence(path, vocab, max_frames=args.max_frames,
                                log_path=args.log_path or None,
                                frame_timeout_s=args.frame_timeout_s or 60.0,
                                loop_closing=args.loop_closing, sim3_guard=args.sim3_guard)
        traj = run.trajectory(rig)
        if args.tum_path and traj is not None:
            write_tum(args.tum_path, traj)
        if args.camera_tum:
            stamps, T_cw = run.camera_poses()  # noqa: N806
            if len(stamps):
                write_tum(args.camera_tum, Trajectory.from_matrices(
                    stamps, np.linalg.inv(T_cw), frame_id='left_optical_0',
                    child_frame_id='left_optical'))
        if args.json:
            Path(args.json).write_text(json.dumps(run.stats(), indent=2) + '\n')
    except VslamWeatherError as err:
        print(f'{PROG}: error: {err}', file=sys.stderr, flush=True)
        return 1
    out = f', TUM -> {args.tum_path}' if args.tum_path and traj is not None else ''
    print(f'orbslam3 offline: {path}: {run.summary()}{out}', flush=True)
    return 0


def make_node(args: argparse.Namespace):  # -> rclpy Node (imported here: offline needs none)
    from nav_msgs.msg import Odometry
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import CameraInfo, Image

    from vslam_weather_ros.evaluation.trajectory import optical_to_base_matrices, TumWriter
    from vslam_weather_ros.frames import Pose
    from vslam_weather_ros.nodes.runtime import coerce_parameter, running, say
    from vslam_weather_ros.ros import messages, qos
    from vslam_weather_ros.ros.stereo_pairs import PairQueue, StereoPairer, TransportGaps
    from vslam_weather_ros.slam.orbslam3_runner import (
        ChildFailure, Orbslam3Process, to_gray, TRACKED)
    from vslam_weather_ros.topics import TOPICS

    class Orbslam3Node(Node):
        """Callbacks only pair and queue; one worker thread feeds ORB-SLAM3 (see module doc)."""

        def __init__(self) -> None:
            overrides = [Parameter(f.name, value=getattr(args, f.name))
                         for f in fields(Orbslam3NodeConfig)
                         if getattr(args, f.name, None) is not None]
            super().__init__('orbslam3', parameter_overrides=overrides)
            values = {}
            for f in fields(Orbslam3NodeConfig):
                self.declare_parameter(f.name, f.default,
                                       ParameterDescriptor(dynamic_typing=True))
                values[f.name] = coerce_parameter(f.name, self.get_parameter(f.name).value,
                                                  type(f.default))
            self.config = Orbslam3NodeConfig(**values)
            args.vocabulary = self.config.vocabulary
            self.vocabulary = _vocabulary_unless_stopped(args, self.get_logger().info)
            self._tum = TumWriter(self.config.tum_path) if self.config.tum_path else None
            profile = qos.QosSpec.from_strings(self.config.qos, self.config.depth).profile()
            self._pub = self.create_publisher(Odometry, ODOM_TOPIC, qos.odometry_qos())
            self._info: dict[str, CameraInfo] = {}
            self._pairs = StereoPairer(self.config.max_pending)
            self._queue = PairQueue(self.config.queue_size)
            self._gaps = TransportGaps()
            self._proc: Optional[Orbslam3Process] = None
            self._rig = None
            self._stopping = threading.Event()
            self.failure: Optional[ChildFailure] = None
            self.state = ''
            self.frames = 0
            self._loops_said = 0  # loop detections already logged
            self.published = 0
            self._worker: Optional[threading.Thread] = None
            if self.vocabulary is None:
                self.get_logger().info('stopped while building the vocabulary')
                return
            for cam in ('left', 'right'):
                self.create_subscription(Image, TOPICS.image(cam),
                                         lambda m, i, c=cam: self._on_image(c, m, i), profile)
                self.create_subscription(CameraInfo, TOPICS.info(cam),
                                         lambda m, c=cam: self._on_info(c, m), profile)
            self._worker = threading.Thread(target=self._work, name='orbslam3-feeder',
                                            daemon=True)
            self._worker.start()
            self.get_logger().info(
                f'vocabulary {self.vocabulary}; waiting for {TOPICS.left_image} + '
                f'{TOPICS.right_image} (+ camera_info); publishing {ODOM_TOPIC}')

        # ---------------------------------------------------------------- executor thread
        def _on_info(self, camera: str, msg: CameraInfo) -> None:
            self._info[camera] = msg
            if self._rig is None and len(self._info) == 2:
                self._rig = messages.camera_info_to_rig(self._info['left'], self._info['right'])
                self._queue.wake()  # the worker starts ORB-SLAM3 now

        def _on_image(self, camera: str, msg: Image, info: dict) -> None:
            stamp_ns = messages.msg_to_stamp_ns(msg.header.stamp)
            missing = self._gaps.seen(camera, int(info.get('publication_sequence_number', 0)))
            if missing:
                self.get_logger().warning(
                    f'{missing} {camera} image(s) lost in transport before stamp '
                    f'{ns_to_seconds_text(stamp_ns)} (the publisher '
                    f'history moved on; raise its depth or lower the rate); '
                    f'{self._gaps.lost} so far', throttle_duration_sec=5.0)
            pair = self._pairs.add(camera, stamp_ns, msg)
            if pair is None or self.failure is not None:
                return
            stamp, left, right = pair
            grey = (to_gray(messages.image_to_rgb(left)), to_gray(messages.image_to_rgb(right)))
            dropped = self._queue.put((stamp, *grey))
            if dropped is not None:
                self.get_logger().warning(
                    f'ORB-SLAM3 is behind: {self.config.queue_size} pairs queued, dropped the '
                    f'oldest (stamp {dropped[0]} ns); {self._queue.dropped} dropped so far '
                    f'(lower the player rate, or raise queue_size)', throttle_duration_sec=5.0)

        # ---------------------------------------------------------------- worker thread
        def _work(self) -> None:
            """Start ORB-SLAM3 once the rig is known, then track every queued pair in order."""
            while not self._stopping.is_set():
                if self._rig is None or self.failure is not None:
                    self._queue.wait(0.1)
                    continue
                if self._proc is None and not self._start():
                    return
                item = self._queue.get(0.1)
                if item is not None:
                    self._track(*item)

        def _start(self) -> bool:
            rig = self._rig
            self._proc = Orbslam3Process(self.vocabulary, rig, 30.0, wait=False,
                                         log_path=self.config.log_path or None,
                                         frame_timeout_s=self.config.frame_timeout_s,
                                         loop_closing=self.config.loop_closing,
                                         sim3_guard=self.config.sim3_guard)
            try:
                self._proc.wait_ready()
            except ChildFailure as failure:
                if not self._stopping.is_set():
                    self._fail(failure, 'ORB-SLAM3 did not start')
                return False
            guard = 'with' if self._proc.guarded else 'without'
            self.get_logger().info(f'ORB-SLAM3 started (pid {self._proc.pid}) for '
                                   f'{rig.width}x{rig.height}, baseline {rig.baseline_m:g} m, '
                                   f'{guard} the Sim3 abort guard')
            return True

        def _fail(self, failure: ChildFailure, what: str) -> None:
            self.failure = failure
            self._queue.clear()
            self.get_logger().error(f'{what}: {failure}; no more poses from this run')

        def _track(self, stamp_ns: int, left: np.ndarray, right: np.ndarray) -> None:
            assert self._proc is not None
            try:
                reply = self._proc.track(self.frames, stamp_ns, left, right)
            except ChildFailure as failure:
                if not self._stopping.is_set():  # killed by our own stop: not ORB-SLAM3's fault
                    self._fail(failure, f'tracking failure (stamp {stamp_ns} ns)')
                return
            self.frames += 1
            if self._proc.map_log.detections > self._loops_said:  # poses may jump from here on
                self._loops_said = self._proc.map_log.detections
                self.get_logger().warning(f'ORB-SLAM3 detected a loop/merge at frame '
                                          f'{reply.index} (stamp {stamp_ns} ns)')
            if reply.state != self.state:
                log = self.get_logger().info if reply.state == TRACKED else \
                    self.get_logger().warning
                log(f'tracking state {reply.state} at frame {reply.index} (stamp {stamp_ns} ns,'
                    f' {reply.keyframes} keyframes)')
                self.state = reply.state
            if reply.T_cw is None:
                return
            T_map_base = Pose.from_matrix(  # noqa: N806
                optical_to_base_matrices(np.linalg.inv(reply.T_cw), self._rig))
            if self._tum is not None:
                self._tum.write(stamp_ns, T_map_base.position, T_map_base.quat_wxyz)
            try:
                self._pub.publish(messages.odometry_msg(
                    T_map_base, stamp_ns, self.config.frame_id, self.config.child_frame_id))
            except Exception:  # noqa: BLE001 - the context went away under us (a shutdown)
                if running(self.context):
                    raise
                return
            self.published += 1

        # ---------------------------------------------------------------- stop
        def destroy_node(self) -> None:
            """Stop the worker after its frame, end and reap ORB-SLAM3, then the end line."""
            self._stopping.set()
            self._queue.wake()
            if self._worker is not None:
                self._worker.join(STOP_GRACE_S)
                if self._worker.is_alive() and self._proc is not None:
                    self._proc.kill()  # hung, or still loading: its pending wait fails now
                    self._worker.join(STOP_GRACE_S)
            events = ''
            if self._proc is not None:
                self._proc.close(timeout_s=STOP_GRACE_S)  # reaped on every path
                ev = self._proc.events
                events = (f', {ev.get("new_maps", 0)} new maps, {ev.get("loops", 0)} loops, '
                          f'{ev.get("sim3_rescues", 0)} degenerate Sim3 samples skipped')
                self._proc.cleanup()
            if self._tum is not None:
                self._tum.close()
            crash = f'; {self.failure}' if self.failure else ''
            q, pairs = self._queue, self._pairs
            # say, not the logger: after Ctrl-C the context (and /rosout) is already gone.
            say(f'orbslam3 done: {self.frames} pairs tracked, {self.published} poses published'
                f'{events}, {q.dropped} pairs dropped (ORB-SLAM3 behind), {len(q)} left '
                f'unprocessed at stop, {self._gaps.lost} images lost in transport, '
                f'{pairs.unpaired + pairs.waiting} unpaired images dropped, '
                f'{pairs.late} pairs completed too late{crash}')
            super().destroy_node()

    return Orbslam3Node()


def main(argv: Optional[Sequence[str]] = None) -> int:
    from vslam_weather_ros.nodes.runtime import cli_args

    args = build_parser().parse_args(cli_args(argv))
    if args.path is not None or args.seq is not None:
        return run_offline(args)
    from vslam_weather_ros.nodes.runtime import fail, run_node
    from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available

    why = orbslam3_available()
    if why:
        return fail(PROG, why)
    return run_node(lambda _rest: make_node(args), argv, prog=PROG)


if __name__ == '__main__':
    sys.exit(main())
