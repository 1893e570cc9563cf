"""``ros2 run vslam_weather_ros stereo_vo``: the baseline stereo VO as a ROS 2 node.

Subscribes ``/stereo/{left,right}/image_raw`` and ``/stereo/{left,right}/camera_info`` (rig from
the wire: K, and the baseline from the right P's Tx), pairs images by identical header stamp,
runs :class:`vslam_weather_ros.vo.stereo_vo.StereoVO` on each pair and publishes
``nav_msgs/Odometry`` (``map`` -> ``base_link``) on ``/vo/odom`` with the images' stamp; frames
where tracking is lost get no message (and a log line), so the evaluation sees the gap.  With
``tum_path`` it also writes a TUM trajectory, completed on shutdown.  Any other SLAM node plugs
into the launch files and the sweep the same way: stereo topics in, Odometry/PoseStamped out.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import sys
from typing import Any, Optional, Sequence

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.evaluation.trajectory import TumWriter
from vslam_weather_ros.nodes.runtime import cli_args, run_node, say
from vslam_weather_ros.ros import messages, qos
from vslam_weather_ros.topics import FRAME_IDS, TOPICS
from vslam_weather_ros.vo.stereo_vo import StereoVO, StereoVoConfig, TrackStatus

PROG = 'stereo_vo'
VO_ODOM_TOPIC = '/vo/odom'


@dataclass(frozen=True)
class VoNodeConfig:
    """Node parameters besides the VO's own (``config/stereo_vo.yaml`` mirrors both)."""

    tum_path: str = ''
    frame_id: str = FRAME_IDS.map
    child_frame_id: str = FRAME_IDS.base
    qos: str = 'reliable'
    depth: int = 30
    max_pending: int = 30

    def __post_init__(self) -> None:
        qos.QosSpec.from_strings(self.qos, self.depth)
        if self.max_pending < 1:
            raise ParameterError(f'parameter max_pending: {self.max_pending} must be >= 1')
        if not self.frame_id or not self.child_frame_id:
            raise ParameterError('parameters frame_id and child_frame_id must not be empty')


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Baseline stereo visual odometry: stereo images in, '
        f'nav_msgs/Odometry on {VO_ODOM_TOPIC} out. Flags override ROS parameters.')
    p.add_argument('--tum', dest='tum_path', metavar='FILE',
                   help='also write the trajectory as a TUM file (must not exist)')
    p.add_argument('--qos', choices=sorted(qos.RELIABILITIES),
                   help='subscription reliability (default reliable)')
    p.add_argument('--depth', type=int, help='subscription history depth')
    off = p.add_argument_group(
        'offline mode', 'run the same VO on a native sequence without DDS (fast, deterministic)')
    src = off.add_mutually_exclusive_group()
    src.add_argument('--path', metavar='DIR', help='native sequence folder')
    src.add_argument('--seq', metavar='ID', help='sequence id under the data root')
    off.add_argument('--data-root', metavar='DIR',
                     help='where --seq looks ($VSLAM_WEATHER_DATA, XDG)')
    off.add_argument('--max-frames', type=int, metavar='N', help='only the first N pairs')
    off.add_argument('--vo-params', metavar='YAML',
                     help='stereo_vo.yaml-style VO parameters (default: the built-in ones)')
    return p


def run_offline(args: argparse.Namespace) -> int:
    """``--path``/``--seq``: no rclpy, no DDS; the TUM file is the output."""
    from vslam_weather_ros.errors import SequenceError, VslamWeatherError
    from vslam_weather_ros.paths import data_root, resolve_sequence
    from vslam_weather_ros.vo.stereo_vo import config_from_yaml, run_sequence

    try:
        if args.max_frames is not None and args.max_frames < 1:
            raise ParameterError(f'--max-frames {args.max_frames}: must be >= 1')
        path = args.path
        if args.seq is not None:
            located = resolve_sequence(args.seq, data_root(args.data_root))
            if located.kind != 'native':
                raise SequenceError(f'{located.path}: offline mode needs a native sequence '
                                    f'folder (convert the bag with `export --to native`)')
            path = str(located.path)
        config = config_from_yaml(args.vo_params) if args.vo_params else StereoVoConfig()
        tum = TumWriter(args.tum_path) if args.tum_path else None
        try:
            run = run_sequence(path, config, max_frames=args.max_frames)
        except BaseException:
            if tum is not None:
                tum.abort()
            raise
        if tum is not None:
            for res in run.results:
                if res.T_map_base is not None:
                    tum.write(res.stamp_ns, res.T_map_base.position, res.T_map_base.quat_wxyz)
            tum.close()
    except VslamWeatherError as err:
        print(f'{PROG}: error: {err}', file=sys.stderr, flush=True)
        return 1
    stats = run.stats
    posed = sum(r.T_map_base is not None for r in run.results)
    out = f', TUM -> {args.tum_path}' if args.tum_path else ''
    print(f'stereo_vo offline: {path}: {stats["frames"]} pairs, {posed} poses, '
          f'{stats["lost"]} lost, {stats["keyframes"]} keyframes, '
          f'{stats["ms_per_frame"]:.1f} ms/pair{out}', flush=True)
    return 0


def _declared_value(node: Node, name: str, default: Any) -> Any:
    node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
    value = node.get_parameter(name).value
    if isinstance(default, bool) != isinstance(value, bool) or (
            isinstance(default, str) != isinstance(value, str)):
        raise ParameterError(f'parameter {name}: {value!r} has the wrong type '
                             f'(default {default!r})')
    return value


class StereoVoNode(Node):
    def __init__(self, args: argparse.Namespace) -> None:
        overrides = [Parameter(f.name, value=getattr(args, f.name))
                     for f in fields(VoNodeConfig) if getattr(args, f.name, None) is not None]
        super().__init__('stereo_vo', parameter_overrides=overrides)
        self.config = VoNodeConfig(**{f.name: _declared_value(self, f.name, f.default)
                                      for f in fields(VoNodeConfig)})
        self.vo_config = StereoVoConfig.from_mapping(
            {f.name: _declared_value(self, f.name, f.default) for f in fields(StereoVoConfig)})
        self._tum = TumWriter(self.config.tum_path) if self.config.tum_path else None
        profile = qos.QosSpec.from_strings(self.config.qos, self.config.depth).profile()
        self._pub = self.create_publisher(Odometry, VO_ODOM_TOPIC, qos.odometry_qos())
        self._info: dict[str, CameraInfo] = {}
        self._pending: dict[str, dict[int, Image]] = {'left': {}, 'right': {}}
        self._ready: list[tuple[int, Image, Image]] = []
        self._vo: Optional[StereoVO] = None
        self._was_lost = False
        self.published = 0
        self.dropped_unpaired = 0
        self.dropped_late = 0
        self._last_stamp: Optional[int] = None
        for cam in ('left', 'right'):
            self.create_subscription(Image, TOPICS.image(cam),
                                     lambda msg, c=cam: self._on_image(c, msg), profile)
            self.create_subscription(CameraInfo, TOPICS.info(cam),
                                     lambda msg, c=cam: self._on_info(c, msg), profile)
        tum = f', TUM -> {self.config.tum_path}' if self._tum else ''
        self.get_logger().info(
            f'waiting for {TOPICS.left_image} + {TOPICS.right_image} (+ camera_info); '
            f'publishing {VO_ODOM_TOPIC}{tum}')

    def _rig(self) -> Optional[StereoRig]:
        if 'left' not in self._info or 'right' not in self._info:
            return None
        return messages.camera_info_to_rig(self._info['left'], self._info['right'])

    def _on_image(self, camera: str, msg: Image) -> None:
        stamp = messages.msg_to_stamp_ns(msg.header.stamp)
        self._pending[camera][stamp] = msg
        other = self._pending['right' if camera == 'left' else 'left']
        if stamp not in other:
            self._trim()
            return
        left = self._pending['left'].pop(stamp)
        right = self._pending['right'].pop(stamp)
        # Older halves stay: the two topics are delivered independently, so the other half of
        # an older pair may still be queued.  _trim bounds what waits.
        if self._last_stamp is not None and stamp <= self._last_stamp:
            self.dropped_late += 1  # completed after a newer pair was processed
            return
        self._ready.append((stamp, left, right))
        self._drain()

    def _on_info(self, camera: str, msg: CameraInfo) -> None:
        self._info[camera] = msg
        if self._ready:
            self._drain()

    def _drain(self) -> None:
        """Process complete pairs in order; hold them while the camera_info is still missing."""
        if self._vo is None:
            rig = self._rig()
            if rig is None:
                while len(self._ready) > self.config.max_pending:
                    self._ready.pop(0)
                    self.dropped_unpaired += 1
                return
            self._vo = StereoVO(rig, self.vo_config)
            self.get_logger().info(f'rig from camera_info: {rig.width}x{rig.height}, '
                                   f'fx={rig.fx:g}, baseline={rig.baseline_m:g} m')
        self._ready.sort(key=lambda item: item[0])
        while self._ready:
            stamp, left, right = self._ready.pop(0)
            self._last_stamp = stamp
            self._process(stamp, left, right)

    def _trim(self) -> None:
        for side in self._pending.values():
            while len(side) > self.config.max_pending:
                del side[min(side)]
                self.dropped_unpaired += 1

    def _process(self, stamp_ns: int, left: Image, right: Image) -> None:
        assert self._vo is not None
        result = self._vo.process(stamp_ns, messages.image_to_rgb(left),
                                  messages.image_to_rgb(right))
        if result.status is TrackStatus.LOST:
            if not self._was_lost:
                self.get_logger().warning(
                    f'tracking lost at stamp {stamp_ns} ns ({result.tracked} tracks); no pose '
                    f'is published until it re-initialises')
            self._was_lost = True
            return
        if self._was_lost:
            self.get_logger().warning(f're-initialised at stamp {stamp_ns} ns from the motion '
                                      f'model (the gap is not recovered)')
            self._was_lost = False
        pose = result.T_map_base
        assert pose is not None
        self._pub.publish(messages.odometry_msg(pose, stamp_ns, self.config.frame_id,
                                                self.config.child_frame_id))
        self.published += 1
        if self._tum is not None:
            self._tum.write(stamp_ns, pose.position, pose.quat_wxyz)

    def destroy_node(self) -> None:
        if self._tum is not None:
            self._tum.close()
        stats = self._vo.stats.as_dict() if self._vo else {'frames': 0}
        # say, not the logger: after an external shutdown the context (and /rosout) is gone.
        say(
            f'stereo_vo done: {stats.get("frames", 0)} pairs, {self.published} poses published, '
            f'{stats.get("lost", 0)} lost, {stats.get("keyframes", 0)} keyframes, '
            f'{stats.get("ms_per_frame", 0.0):.1f} ms/pair, {self.dropped_unpaired} unpaired '
            f'images dropped, {self.dropped_late} pairs completed too late')
        super().destroy_node()


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(cli_args(argv))
    if args.path is not None or args.seq is not None:
        return run_offline(args)
    return run_node(lambda _rest: StereoVoNode(args), argv, prog=PROG)


if __name__ == '__main__':
    sys.exit(main())
