"""``ros2 run vslam_weather_ros orbslam3``: the real ORB-SLAM3 (stereo) as a ROS 2 node.

Subscribes ``/stereo/{left,right}/image_raw`` + ``camera_info`` (the rig from the wire, as
``stereo_vo``), pairs images by identical stamp and feeds them to ORB-SLAM3 in a child process
(:class:`vslam_weather_ros.slam.orbslam3_runner.Orbslam3Process`); publishes
``nav_msgs/Odometry`` ``map`` -> ``base_link`` on ``/orbslam3/odom`` for every tracked frame
and logs each tracking-state change.  A crash or hang of ORB-SLAM3 is logged as a tracking
failure with the frame where it happened; the node stays up (publishing nothing more), so a
launch or a sweep records the failure instead of losing the run.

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
from typing import Optional, Sequence

import numpy as np

from vslam_weather_ros.errors import ParameterError, VslamWeatherError

PROG = 'orbslam3'
ODOM_TOPIC = '/orbslam3/odom'


@dataclass(frozen=True)
class Orbslam3NodeConfig:
    """Node parameters (``config/orbslam3.yaml`` mirrors them)."""

    vocabulary: str = ''
    tum_path: str = ''
    frame_id: str = 'map'
    child_frame_id: str = 'base_link'
    qos: str = 'reliable'
    depth: int = 30
    max_pending: int = 30
    frame_timeout_s: float = 60.0
    log_path: str = ''

    def __post_init__(self) -> None:
        if self.max_pending < 1 or self.depth < 1:
            raise ParameterError('parameters depth and max_pending must be >= 1')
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
                                frame_timeout_s=args.frame_timeout_s or 60.0)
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
    from vslam_weather_ros.nodes.runtime import coerce_parameter
    from vslam_weather_ros.ros import messages, qos
    from vslam_weather_ros.slam.orbslam3_runner import (
        ChildFailure, Orbslam3Process, to_gray, TRACKED)
    from vslam_weather_ros.topics import TOPICS

    class Orbslam3Node(Node):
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
            self.vocabulary = _vocabulary(args, lambda m: self.get_logger().info(m))
            self._tum = TumWriter(self.config.tum_path) if self.config.tum_path else None
            profile = qos.QosSpec.from_strings(self.config.qos, self.config.depth).profile()
            self._pub = self.create_publisher(Odometry, ODOM_TOPIC, qos.odometry_qos())
            self._info: dict[str, CameraInfo] = {}
            self._pending: dict[str, dict[int, Image]] = {'left': {}, 'right': {}}
            self._proc: Optional[Orbslam3Process] = None
            self._T_bc = None
            self.failure: Optional[ChildFailure] = None
            self.state = ''
            self.frames = 0
            self.published = 0
            self.dropped = 0
            for cam in ('left', 'right'):
                self.create_subscription(Image, TOPICS.image(cam),
                                         lambda m, c=cam: self._on_image(c, m), profile)
                self.create_subscription(CameraInfo, TOPICS.info(cam),
                                         lambda m, c=cam: self._info.__setitem__(c, m),
                                         profile)
            self.get_logger().info(
                f'vocabulary {self.vocabulary}; waiting for {TOPICS.left_image} + '
                f'{TOPICS.right_image} (+ camera_info); publishing {ODOM_TOPIC}')

        def _start(self) -> bool:
            if self._proc is not None:
                return True
            if 'left' not in self._info or 'right' not in self._info:
                return False
            rig = messages.camera_info_to_rig(self._info['left'], self._info['right'])
            self._proc = Orbslam3Process(self.vocabulary, rig, 30.0,
                                         log_path=self.config.log_path or None,
                                         frame_timeout_s=self.config.frame_timeout_s)
            self._rig = rig
            self.get_logger().info(f'ORB-SLAM3 started (pid {self._proc.pid}) for '
                                   f'{rig.width}x{rig.height}, baseline {rig.baseline_m:g} m')
            return True

        def _on_image(self, camera: str, msg: Image) -> None:
            stamp = messages.msg_to_stamp_ns(msg.header.stamp)
            mine = self._pending[camera]
            mine[stamp] = msg
            if all(stamp in side for side in self._pending.values()):
                left = self._pending['left'].pop(stamp)
                right = self._pending['right'].pop(stamp)
                for side in self._pending.values():  # older halves can never pair now
                    for old in [s for s in side if s < stamp]:
                        del side[old]
                        self.dropped += 1
                self._track(stamp, left, right)
            while len(mine) > self.config.max_pending:
                del mine[min(mine)]
                self.dropped += 1

        def _track(self, stamp_ns: int, left: Image, right: Image) -> None:
            if self.failure is not None:
                return
            try:
                if not self._start():
                    self.dropped += 1
                    return
                reply = self._proc.track(self.frames, stamp_ns,
                                         to_gray(messages.image_to_rgb(left)),
                                         to_gray(messages.image_to_rgb(right)))
            except ChildFailure as failure:
                self.failure = failure
                self.get_logger().error(f'tracking failure: {failure} (stamp {stamp_ns} ns); '
                                        f'no more poses from this run')
                return
            self.frames += 1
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
            self._pub.publish(messages.odometry_msg(T_map_base, stamp_ns, self.config.frame_id,
                                                    self.config.child_frame_id))
            self.published += 1
            if self._tum is not None:
                self._tum.write(stamp_ns, T_map_base.position, T_map_base.quat_wxyz)

        def destroy_node(self) -> None:
            events = ''
            if self._proc is not None:
                self._proc.close(timeout_s=5.0)  # the child ends when its socket closes
                ev = self._proc.events
                events = (f', {ev.get("new_maps", 0)} new maps, {ev.get("loops", 0)} loops')
                self._proc.cleanup()
            if self._tum is not None:
                self._tum.close()
            crash = f'; {self.failure}' if self.failure else ''
            # print, not the logger: after Ctrl-C the context (and /rosout) is already gone.
            print(f'orbslam3 done: {self.frames} pairs, {self.published} poses published'
                  f'{events}, {self.dropped} images dropped{crash}', flush=True)
            super().destroy_node()

    return Orbslam3Node()


def main(argv: Optional[Sequence[str]] = None) -> int:
    from vslam_weather_ros.nodes.runtime import cli_args

    args = build_parser().parse_args(cli_args(argv))
    if args.path is not None or args.seq is not None:
        return run_offline(args)
    from vslam_weather_ros.nodes.runtime import run_node
    from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available

    why = orbslam3_available()
    if why:
        print(f'{PROG}: error: {why}', file=sys.stderr, flush=True)
        return 1
    return run_node(lambda _rest: make_node(args), argv, prog=PROG)


if __name__ == '__main__':
    sys.exit(main())
