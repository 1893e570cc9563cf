"""``ros2 run vslam_weather_ros sim --ros-args -p seq:=urban_default``: the simulator, live.

Publishes what the player publishes (stereo ``rgb8`` images, camera infos, ground-truth odometry
``map`` -> ``base_link`` and the same transform on ``/tf``, ``/clock`` on simulated time,
``/tf_static``; both TF topics where tf2_msgs is installed), straight from
:class:`~vslam_weather_ros.sim.simulator.Simulator` instead of from files.  Paced to the wall
clock by default (``realtime:=true``: frame i goes out at start + i / rate_hz, or at once when
rendering is behind); ``realtime:=false`` runs as fast as it renders and publishes ``/clock`` so
``use_sim_time`` consumers follow.  It stops at the end of the route, or starts the route again
with ``loop:=true`` (stamps keep increasing).

The weather parameters (``rain`` ... ``fog``, AirSim's names) start from the ``seq`` id's weather
and can be changed while running (``ros2 param set /sim fog 0.75``): particles, fog/dust and
lights follow within three frames (the frames already handed to the camera processes keep the
old weather).  Road cover (``road_*``) is baked into the road texture and
other parameters shape the world or the car, so changing those needs a restart; the parameter
service says so.  A thin adapter: every decision is in the core.

Pipeline: on two or more CPUs (the default ``camera_processes:=auto``) the left and the right
camera render in two camera processes, one per core, as ``generate`` does
(:func:`~vslam_weather_ros.sim.camera_workers.live_frames`), straight into shared memory that
the image messages point at: rclpy copies each image once, into DDS.  ``camera_processes:=false``
(and ``auto`` on one CPU) renders both cameras in this process with two llvmpipe threads and
the messages point at the renderer's buffers.  With a subscriber process on the two cores the
camera processes delivered 30 pairs/s where the node's process reached 23-25
(docs/simulation.md, Live throughput).  Same pixels as ``generate`` for the same id and seed
either way (tested).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import os
import threading
import time
from typing import Any, Optional, Sequence

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

from vslam_weather_ros.camera import CAMERAS, StereoRig
from vslam_weather_ros.catalog import (check_world_weather, custom_sequence, parse_sequence_id,
                                       ROAD_PARAMETERS, SequenceSpec, WORLDS)
from vslam_weather_ros.errors import ParameterError, VslamWeatherError
from vslam_weather_ros.frames import body_ned_to_base_flu
from vslam_weather_ros.nodes.runtime import coerce_parameter, parse_cli, run_node, running, say
from vslam_weather_ros.playback.gate import SubscriberGate
from vslam_weather_ros.ros import messages, qos, static_tf
from vslam_weather_ros.ros.ground_truth_tf import create_tf_publisher
from vslam_weather_ros.sim.camera_workers import CameraProcesses, live_frames
from vslam_weather_ros.sim.simulator import DEFAULT_EPOCH_NS, SimConfig, SimFrame, Simulator
from vslam_weather_ros.topics import FRAME_IDS, TOPICS
from vslam_weather_ros.weather import PARAMETER_NAMES, WeatherParams

PROG = 'sim'
CAMERA_PROCESS_MODES = ('auto', 'true', 'false')


@dataclass(frozen=True)
class SimNodeConfig:
    """The node's parameters except the weather (``config/sim.yaml`` mirrors these).

    Attributes:
        seq: catalog id giving world and weather ('' or ``none``: ``world`` + the weather
            parameters; on a shell ``-p seq:=none``, as rcl cannot parse ``-p seq:=``).
        world: ``urban`` or ``terrain`` with ``seq:=none`` ('' = urban there); with a
            catalog ``seq`` it must be '' or that id's world (a contradiction is an error,
            never silently ignored).
        seed: world seed (all weathers of a world share it).
        width, height: image size; intrinsics scale with it.
        rate_hz: captures per second of simulated time.
        realtime: pace to the wall clock; false = as fast as possible with ``/clock``.
        clock: publish ``/clock`` also when ``realtime`` is true.
        loop: start the route again at its end.
        max_frames: stop after this many frames (0 = the whole route, every lap).
        epoch_ns: stamp of frame 0.
        qos: ``reliable`` or ``best_effort`` for images, camera infos and odometry.
        depth: their QoS history depth.
        wait_for_subscribers: hold the first frame until an image topic has this many.
        publish_tf: the ground truth also on ``/tf`` (``ros.ground_truth_tf``: off when a
            SLAM node broadcasts a transform to ``base_link`` itself).
        camera_processes: ``true`` renders the two cameras in two processes (one per core,
            as ``generate``), ``false`` both in the node's process (two llvmpipe threads);
            ``auto`` (default) picks processes when this process may run on two or more CPUs
            (:func:`camera_processes_pay_off`).
    """

    seq: str = 'urban_default'
    world: str = ''
    seed: int = 0
    width: int = 800
    height: int = 600
    rate_hz: float = 30.0
    realtime: bool = True
    clock: bool = False
    loop: bool = False
    max_frames: int = 0
    epoch_ns: int = DEFAULT_EPOCH_NS
    qos: str = 'reliable'
    depth: int = 10
    wait_for_subscribers: int = 0
    publish_tf: bool = True
    camera_processes: str = 'auto'

    def __post_init__(self) -> None:
        qos.QosSpec.from_strings(self.qos, self.depth)
        if self.camera_processes not in CAMERA_PROCESS_MODES:
            raise ParameterError(f'parameter camera_processes: {self.camera_processes!r} is '
                                 f'not one of {", ".join(CAMERA_PROCESS_MODES)}')
        if (self.max_frames < 0 or self.wait_for_subscribers < 0 or self.seed < 0
                or self.epoch_ns < 0):
            raise ParameterError('parameters max_frames, wait_for_subscribers, seed and '
                                 'epoch_ns must be >= 0')
        if self.world not in ('', *WORLDS):
            raise ParameterError(f'parameter world: {self.world!r} is not urban or terrain')
        if not self.custom and self.world:
            world = parse_sequence_id(self.seq).world
            if self.world != world:
                raise ParameterError(
                    f'parameter world:={self.world} contradicts seq:={self.seq} ({world}); '
                    'leave world unset, or use seq:=none with world and weather parameters')

    def use_camera_processes(self, weather: WeatherParams) -> bool:
        if self.camera_processes == 'auto':
            return camera_processes_pay_off()
        return self.camera_processes == 'true'

    @property
    def custom(self) -> bool:
        return self.seq in ('', 'none')

    @property
    def rig(self) -> StereoRig:
        return StereoRig.paper(self.width, self.height)

    def sequence(self, weather: WeatherParams | None) -> SequenceSpec:
        """The catalog entry of ``seq`` (or a custom one), with ``weather`` if given."""
        spec = (custom_sequence('live', self.world or 'urban', WeatherParams()) if self.custom
                else parse_sequence_id(self.seq))
        if weather is None:
            return spec
        return SequenceSpec(spec.id, spec.world, spec.family, spec.level,
                            check_world_weather(spec.world, weather))


def camera_processes_pay_off() -> bool:
    """True when the node may use two or more CPUs: then each camera gets its own process.

    Measured with a subscriber process on the 2-core machine (2026-12-15 21:50, bench_sim,
    real time): camera processes 30.4 / 30.2 pairs/s for urban_default / terrain_default
    against 23.9 / 22.8 with both cameras in the node's process, at equal or less CPU per
    pair (61 vs 64-69 ms with the subscriber); in heavy weather 29-31 against 22-25, since
    the per-image weather passes then run on both cores.  An earlier, faster hour of the same
    VM had clear air at 30 Hz either way, which is why ``auto`` once kept clear air in one
    process.  On a single CPU two processes only add copies.
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return cpus >= 2


class SimNode(Node):
    """Drives the simulator and publishes every capture; :meth:`run` is the loop."""

    def __init__(self) -> None:
        super().__init__('sim')
        dyn = ParameterDescriptor(dynamic_typing=True)
        values = {}
        for f in fields(SimNodeConfig):
            self.declare_parameter(f.name, f.default, dyn)
            value = self.get_parameter(f.name).value
            if f.name == 'camera_processes' and isinstance(value, bool):
                value = str(value).lower()  # -p camera_processes:=true arrives as a bool
            values[f.name] = coerce_parameter(f.name, value, type(f.default))
        self.config = SimNodeConfig(**values)
        base = self.config.sequence(None).weather
        for name in PARAMETER_NAMES:
            self.declare_parameter(name, getattr(base, name), dyn)
        self.weather = self._weather_from({n: self.get_parameter(n).value
                                           for n in PARAMETER_NAMES})
        self.spec = self.config.sequence(self.weather)
        cfg = self.config
        sim_config = SimConfig(world=self.spec.world, seed=cfg.seed, weather=self.weather,
                               rig=cfg.rig, rate_hz=cfg.rate_hz, epoch_ns=cfg.epoch_ns,
                               max_frames=cfg.max_frames or None,
                               render=not cfg.use_camera_processes(self.weather))
        self.cameras: Optional[CameraProcesses] = None
        if not sim_config.render:
            self.cameras = CameraProcesses(sim_config, output='shared')
        else:
            # Both cameras render here: two llvmpipe threads are 1.3-1.6x faster. Read when
            # the GL context is made (in Simulator).
            os.environ.setdefault('LP_NUM_THREADS', '2')
        try:
            self.sim = Simulator(sim_config)
        except BaseException:
            self._close_cameras()
            raise
        self._pending_weather: Optional[WeatherParams] = None
        self._lock = threading.Lock()
        spec = qos.QosSpec.from_strings(cfg.qos, cfg.depth)
        self._image_pubs = {cam: self.create_publisher(
            Image, TOPICS.image(cam), qos.image_qos(spec.reliability, spec.depth))
            for cam in CAMERAS}
        self._info_pubs = {cam: self.create_publisher(
            CameraInfo, TOPICS.info(cam), qos.camera_info_qos(spec.reliability, spec.depth))
            for cam in CAMERAS}
        self._odom_pub = self.create_publisher(Odometry, TOPICS.odom,
                                               qos.odometry_qos(spec.reliability, spec.depth))
        self._clock_pub = (self.create_publisher(Clock, TOPICS.clock, qos.clock_qos())
                           if cfg.clock or not cfg.realtime else None)
        self._static_tf_pub = static_tf.publish_static_rig_tf(self, cfg.rig, cfg.epoch_ns)
        self._tf_pub = create_tf_publisher(self) if cfg.publish_tf else None
        self._infos = {cam: messages.camera_info_msg(cfg.rig, cam, cfg.epoch_ns,
                                                     FRAME_IDS.optical(cam)) for cam in CAMERAS}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frames = 0
        self.late_ns: list[int] = []

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _weather_from(values: dict[str, Any]) -> WeatherParams:
        return WeatherParams.from_mapping(
            {n: coerce_parameter(n, v, float) for n, v in values.items()})

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Weather changes are taken from the next frame; everything else needs a restart."""
        changes = {}
        for p in params:
            if p.name not in PARAMETER_NAMES:
                return SetParametersResult(successful=False, reason=(
                    f'{p.name} shapes the world, the car or the streams; restart the sim node '
                    'to change it (weather parameters change live)'))
            changes[p.name] = p.value
        try:
            weather = self._weather_from({**self.weather.as_dict(), **changes})
        except VslamWeatherError as err:
            return SetParametersResult(successful=False, reason=str(err))
        for name in ROAD_PARAMETERS:
            if getattr(weather, name) != getattr(self.weather, name):
                return SetParametersResult(successful=False, reason=(
                    f'{name} is baked into the road texture at start-up; restart the sim '
                    'node with the new value'))
        with self._lock:
            self._pending_weather = weather
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ publishing

    def _publish(self, frame: SimFrame) -> None:
        stamp = frame.stamp_ns
        if self._clock_pub is not None:
            self._clock_pub.publish(messages.clock_msg(stamp))
        buf = frame.buffers
        for cam, rgb in (('left', buf.left_rgb), ('right', buf.right_rgb)):
            # copy=False: the message points at the frame's buffer, which stays put until the
            # next frame is requested; publish() copies it once into the C message.
            self._image_pubs[cam].publish(
                messages.image_msg(rgb, stamp, FRAME_IDS.optical(cam), copy=False))
            info = self._infos[cam]
            info.header.stamp = messages.stamp_ns_to_msg(stamp)
            self._info_pubs[cam].publish(info)
        T_map_base = body_ned_to_base_flu(frame.T_ned_body)  # noqa: N806
        self._odom_pub.publish(messages.odometry_msg(
            T_map_base, stamp, FRAME_IDS.map, FRAME_IDS.base,
            twist=(frame.linear_base_mps, frame.angular_base_radps)))
        if self._tf_pub is not None:
            self._tf_pub.publish(messages.tf_message(T_map_base, stamp))
        self.frames += 1

    def _wait_for_subscribers(self) -> bool:
        """Hold the first frame as the player does (``playback.gate``): counts met, then quiet.

        Every publisher counts, not only the first image topic: a stereo consumer whose second
        subscription matched a moment later would otherwise miss the first frames on it.
        """
        gate = SubscriberGate(self.config.wait_for_subscribers)
        pubs = [*self._image_pubs.values(), *self._info_pubs.values(), self._odom_pub,
                *([self._tf_pub] if self._tf_pub is not None else [])]
        while running():
            counts = [p.get_subscription_count() for p in pubs]
            if gate.update(counts, time.monotonic_ns()):
                return True
            time.sleep(0.02)
        return False

    def run(self) -> int:
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        spinner = threading.Thread(target=self._spin, args=(executor,), daemon=True,
                                   name='parameters')
        spinner.start()
        cfg = self.config
        self.get_logger().info(
            f'simulating {self.spec.id} ({self.spec.world}, weather '
            f'{self.weather.to_string()}) at {cfg.width}x{cfg.height}, {cfg.rate_hz:g} Hz, '
            f'{"real time" if cfg.realtime else "as fast as possible with /clock"}'
            f'{", looping" if cfg.loop else ""}, '
            f'{"camera processes" if self.cameras else "cameras in this process"}')
        started = time.monotonic()
        try:
            if self._wait_for_subscribers():
                started = time.monotonic()
                self._loop()
                for pub in (*self._image_pubs.values(), self._odom_pub):
                    if running(self.context):
                        pub.wait_for_all_acked(Duration(seconds=2))
        except KeyboardInterrupt:
            pass
        except _rclpy.RCLError:
            if rclpy.ok(context=self.context):
                raise  # a real failure; a SIGTERM shutdown mid-publish just ends the run
        finally:
            elapsed = time.monotonic() - started
            say(self.report(elapsed))
            executor.shutdown(timeout_sec=1.0)
            spinner.join(timeout=2.0)
        return 0

    def _frames(self):  # noqa: ANN202 - Iterator[SimFrame]
        loop = self.config.loop
        if self.cameras is None:
            return self.sim.frames(loop=loop)
        return live_frames(self.sim, self.cameras, loop=loop)

    def _loop(self) -> None:
        period_s = 1.0 / self.config.rate_hz
        first: Optional[float] = None
        for frame in self._frames():
            if not running():
                return
            if first is None:
                # Pace from the first frame's readiness: filling the camera pipeline (a few
                # renders) is start-up, not lateness.
                first = time.monotonic()
            if self.config.realtime:
                delay = first + frame.index * period_s - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    self.late_ns.append(int(-delay * 1e9))
            self._publish(frame)
            with self._lock:
                pending, self._pending_weather = self._pending_weather, None
            if pending is not None:
                self.sim.set_weather(pending)
                if self.cameras is not None:
                    self.cameras.set_weather(pending)  # from the next frame submitted
                self.weather = pending
                self.get_logger().info(f'weather now {pending.to_string()}')

    def _spin(self, executor: SingleThreadedExecutor) -> None:
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def report(self, elapsed_s: float) -> str:
        fps = self.frames / elapsed_s if elapsed_s > 0 else 0.0
        late = (f'{len(self.late_ns)} frames late (max {max(self.late_ns) / 1e6:.1f} ms)'
                if self.late_ns else 'none late')
        route = 'route complete' if self.sim.controller.finished else 'route not finished'
        return (f'{PROG}: {self.spec.id}: published {self.frames} frames in {elapsed_s:.2f} s '
                f'({fps:.1f} frames/s), {route}; {late}')

    def _close_cameras(self) -> None:
        if self.cameras is not None:
            self.cameras.close()
            self.cameras = None

    def destroy_node(self) -> None:
        self.sim.close()
        self._close_cameras()
        super().destroy_node()


def build_parser() -> argparse.ArgumentParser:
    """No flags of its own: everything is a ROS parameter; ``--help`` lists them."""
    names = ', '.join([f.name for f in fields(SimNodeConfig)] + list(PARAMETER_NAMES))
    return argparse.ArgumentParser(
        prog=PROG, description="Drive the paper's route in MuJoCo and publish the stereo "
        'stream live (the topics of the player).',
        epilog=f'parameters (--ros-args -p NAME:=VALUE; defaults in config/sim.yaml): {names}. '
        'Example: sim --ros-args -p seq:=terrain_fog_50 -p realtime:=false')


def main(argv: Optional[Sequence[str]] = None) -> int:
    parse_cli(build_parser(), argv)  # --help, or exit 2 on stray arguments, before DDS starts
    return run_node(lambda _rest: SimNode(), argv, prog=PROG)


if __name__ == '__main__':
    import sys

    sys.exit(main())
