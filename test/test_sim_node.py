"""The installed ``sim`` node over real DDS: live frames, stamps, ground truth, live weather."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
import signal
import subprocess
from test.helpers import installed_executable, running
from test.test_player import Probe, probe, STREAMS
import threading
from typing import Iterator

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rosgraph_msgs.msg import Clock
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import parse_sequence_id
from vslam_weather_ros.errors import ParameterError, VslamWeatherError
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.frames import body_ned_to_base_flu
from vslam_weather_ros.generate import generate_sequence, GenerationOptions
from vslam_weather_ros.nodes import sim as sim_module
from vslam_weather_ros.nodes.sim import SimNodeConfig
from vslam_weather_ros.ros.messages import image_to_numpy, msg_to_stamp_ns, odometry_to_pose
from vslam_weather_ros.sim.simulator import DEFAULT_EPOCH_NS, drive_route, SimConfig
from vslam_weather_ros.weather import WeatherParams
import yaml

pytestmark = [pytest.mark.dds, pytest.mark.render]
ROOT = Path(__file__).resolve().parents[1]
PERIOD_NS = 33_333_333


@pytest.fixture(scope='module', autouse=True)
def ros_context() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


def sim_node(params: dict[str, object], env: dict[str, str]):  # noqa: ANN201
    """The installed ``sim`` executable with ``-p name:=value`` for each parameter."""
    args = ['--ros-args']
    for name, value in params.items():
        args += ['-p', f'{name}:={value}']
    return running('sim', args, env)


def _set(p: Probe, name: str, value: float | int) -> tuple[bool, str]:
    client = p.node.create_client(SetParameters, '/sim/set_parameters')
    try:
        assert client.wait_for_service(timeout_sec=20.0)
        if isinstance(value, float):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        future = client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=pv)]))
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(10.0)
        result = future.result().results[0]
        return result.successful, result.reason
    finally:
        p.node.destroy_client(client)


def lock_step_run(topics: dict[str, type], params: dict[str, object], env: dict[str, str],
                  frames: int) -> tuple[Probe, str]:
    """Run the node as fast as it goes (``realtime:=false``) to its end; (probe, stdout)."""
    with probe(topics) as p, sim_node({**params, 'max_frames': frames, 'realtime': 'false',
                                       'wait_for_subscribers': 1}, env) as proc:
        assert p.wait(lambda: all(p.count(t) >= frames for t in topics), 90.0), \
            {t: p.count(t) for t in topics}
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    return p, out


def test_streams_frames_with_ground_truth_and_clock(ros_env: dict[str, str]) -> None:
    frames = 8
    p, out = lock_step_run({**STREAMS, '/clock': Clock},
                           {'seq': 'urban_default', 'width': 320, 'height': 240}, ros_env, frames)
    assert f'published {frames} frames' in out
    images = p.msgs('/stereo/left/image_raw')
    stamps = [msg_to_stamp_ns(m.header.stamp) for m in images]
    assert stamps == [DEFAULT_EPOCH_NS + i * PERIOD_NS for i in range(frames)]
    for topic in STREAMS:  # one stamp per frame on every topic
        assert [msg_to_stamp_ns(m.header.stamp) for m in p.msgs(topic)] == stamps
    assert [msg_to_stamp_ns(m.clock) for m in p.msgs('/clock')][:frames] == stamps
    left, right = images[-1], p.msgs('/stereo/right/image_raw')[-1]
    assert (left.encoding, left.width, left.height) == ('rgb8', 320, 240)
    assert left.header.frame_id == 'left_camera_optical_frame'
    pixels = image_to_numpy(left)
    assert pixels.std() > 20 and not np.array_equal(pixels, image_to_numpy(right))
    info = p.msgs('/stereo/right/camera_info')[-1]
    rig = StereoRig.paper(320, 240)
    np.testing.assert_allclose(np.array(info.p).reshape(3, 4), rig.P('right'))
    truth = drive_route(SimConfig('urban', rig=rig, max_frames=frames))
    for i, msg in enumerate(p.msgs('/ground_truth/odom')):
        expected = body_ned_to_base_flu(_pose(truth, i))
        got = odometry_to_pose(msg)
        np.testing.assert_allclose(got.position, expected.position, atol=1e-6)
        assert (msg.header.frame_id, msg.child_frame_id) == ('map', 'base_link')
    assert p.msgs('/ground_truth/odom')[-1].twist.twist.linear.x > 0.1  # driving forward


@pytest.mark.parametrize('seq_id', ['urban_rain_100', 'terrain_dust_50'])
def test_live_frames_are_the_bytes_generate_writes(tmp_path: Path, ros_env: dict[str, str],
                                                   seq_id: str) -> None:
    # Rain: 3-D particles per camera; dust: per-pixel attenuation with depth.  Both node
    # pipelines (camera processes into shared memory, and one process) against the PNGs of
    # generate (camera processes, PNG-encoded) for the same id and seed.
    frames, width, height = 4, 160, 120
    rig = StereoRig.paper(width, height)
    written = generate_sequence(parse_sequence_id(seq_id), tmp_path,
                                GenerationOptions(rig=rig, max_frames=frames), progress=False)
    seq = open_sequence(written.path)
    expected = [seq.read_images(i) for i in range(frames)]
    topics = {t: STREAMS[t] for t in ('/stereo/left/image_raw', '/stereo/right/image_raw')}
    for parallel in ('true', 'false'):
        p, _ = lock_step_run(topics, {'seq': seq_id, 'width': width, 'height': height,
                                      'camera_processes': parallel}, ros_env, frames)
        for cam, topic in enumerate(topics):
            got = [image_to_numpy(m) for m in p.msgs(topic)]
            for i in range(frames):
                assert np.array_equal(got[i], expected[i][cam]), \
                    f'{seq_id} camera_processes:={parallel}: frame {i} {topic} differs'
        assert not np.array_equal(got[0], got[-1])  # frames move, not one image repeated


@pytest.mark.parametrize('parallel', ['false', 'true'])
def test_lock_step_delivers_every_frame_one_period_apart(ros_env: dict[str, str],
                                                         parallel: str) -> None:
    # realtime:=false publishes as fast as it renders: a sim-time consumer must still see
    # every frame, in order, 1/30 s apart, and /clock at each frame's stamp.
    frames = 45
    topics = {'/stereo/left/image_raw': STREAMS['/stereo/left/image_raw'],
              '/stereo/right/image_raw': STREAMS['/stereo/right/image_raw'],
              '/ground_truth/odom': STREAMS['/ground_truth/odom'], '/clock': Clock}
    p, _ = lock_step_run(topics, {'seq': 'terrain_default', 'width': 96, 'height': 72,
                                  'camera_processes': parallel}, ros_env, frames)
    expected = [DEFAULT_EPOCH_NS + i * PERIOD_NS for i in range(frames)]
    for topic in topics:
        msgs = p.msgs(topic)
        stamps = [msg_to_stamp_ns(m.clock if topic == '/clock' else m.header.stamp)
                  for m in msgs]
        assert stamps == expected, topic


def _pose(result, i):  # noqa: ANN001, ANN202
    from vslam_weather_ros.frames import Pose

    return Pose(result.positions_ned[i], result.quats_wxyz[i])


def test_weather_changes_live_and_restart_only_parameters_are_refused(
        ros_env: dict[str, str]) -> None:
    topic = '/stereo/left/image_raw'
    with probe({topic: STREAMS[topic]}) as p, sim_node(
            {'seq': 'urban_default', 'width': 160, 'height': 120, 'max_frames': 400,
             'wait_for_subscribers': 1}, ros_env) as proc:
        assert p.wait(lambda: p.count(topic) >= 3, 60.0)
        ok, reason = _set(p, 'road_wetness', 0.5)
        assert not ok and 'restart' in reason
        ok, reason = _set(p, 'width', 640)
        assert not ok and 'restart' in reason
        ok, reason = _set(p, 'fog', 2.0)
        assert not ok and 'outside [0, 1]' in reason
        ok, _ = _set(p, 'fog', 1.0)
        assert ok
        changed_at = p.count(topic)
        assert p.wait(lambda: p.count(topic) >= changed_at + 12, 30.0)
        proc.terminate()
    arrivals = [t for t, _ in p.got[topic]]
    # Real-time pacing: never ahead of the wall clock (unpaced, 160x120 goes out at 100+ Hz).
    # A node starved of CPU falls behind and then sends what is ready at once, which is
    # allowed, so the check is on the average rate, not on each interval.
    span = arrivals[-1] - arrivals[0]
    assert span >= 0.9 * (len(arrivals) - 1) / 30.0, (span, len(arrivals))
    clear = image_to_numpy(p.msgs(topic)[0]).astype(float)
    foggy = image_to_numpy(p.msgs(topic)[-1]).astype(float)
    # 100 % fog turns the blue sky and the colours to grey airlight, and lowers contrast.
    assert _colourfulness(foggy) < 0.5 * _colourfulness(clear)
    assert foggy.std() < clear.std()


def _colourfulness(rgb: np.ndarray) -> float:
    return float((rgb.max(axis=2) - rgb.min(axis=2)).mean())


def test_world_and_weather_parameters_without_an_id(ros_env: dict[str, str]) -> None:
    topic = '/stereo/left/image_raw'
    with probe({topic: STREAMS[topic]}) as p, sim_node(
            {'seq': 'none', 'world': 'terrain', 'dust': 1, 'width': 64, 'height': 48,
             'max_frames': 3, 'realtime': 'false', 'wait_for_subscribers': 1}, ros_env) as proc:
        assert p.wait(lambda: p.count(topic) >= 3, 60.0)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert 'simulating live (terrain, weather dust=1)' in err + out
    dusty = image_to_numpy(p.msgs(topic)[-1]).astype(float)
    assert dusty[..., 0].mean() > dusty[..., 2].mean()  # ochre airlight: red above blue


def test_bad_sequence_id_is_one_line_and_exit_1(ros_env: dict[str, str]) -> None:
    done = subprocess.run([str(installed_executable('sim')), '--ros-args', '-p',
                           'seq:=terrain_snow_25'], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('sim: error:') and 'not in the catalog' in \
        lines[0]


def test_config_yaml_mirrors_node_defaults() -> None:
    data = yaml.safe_load((ROOT / 'config' / 'sim.yaml').read_text())['sim']['ros__parameters']
    defaults = {f.name: f.default for f in fields(SimNodeConfig)}
    assert data == defaults


def test_help_lists_parameters_and_stray_arguments_exit_2(ros_env: dict[str, str]) -> None:
    exe = str(installed_executable('sim'))
    shown = subprocess.run([exe, '--help'], env=ros_env, capture_output=True, text=True,
                           timeout=30)
    assert shown.returncode == 0 and 'seq:=' in shown.stdout and 'road_wetness' in shown.stdout
    stray = subprocess.run([exe, '--seq', 'urban_default'], env=ros_env, capture_output=True,
                           text=True, timeout=30)
    assert stray.returncode == 2 and 'unrecognized arguments: --seq' in stray.stderr


def test_sigterm_ends_with_the_report_not_a_traceback(ros_env: dict[str, str]) -> None:
    topic = '/stereo/left/image_raw'
    with probe({topic: STREAMS[topic]}) as p, sim_node(
            {'width': 64, 'height': 48, 'wait_for_subscribers': 1}, ros_env) as proc:
        assert p.wait(lambda: p.count(topic) >= 2, 60.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    assert 'Traceback' not in err, err
    assert 'published' in out and 'route not finished' in out


def test_negative_epoch_is_refused_before_anything_is_published() -> None:
    with pytest.raises(ParameterError, match='epoch_ns'):
        SimNodeConfig(epoch_ns=-1)


def test_world_contradicting_the_sequence_id_is_an_error_not_ignored() -> None:
    with pytest.raises(ParameterError, match='world:=terrain contradicts seq:=urban_default'):
        SimNodeConfig(world='terrain')
    assert SimNodeConfig(seq='terrain_fog_50', world='terrain').sequence(None).world == 'terrain'
    assert SimNodeConfig(seq='none').sequence(None).world == 'urban'
    assert SimNodeConfig(seq='none', world='terrain').sequence(None).world == 'terrain'


def test_road_cover_on_terrain_is_refused() -> None:
    config = SimNodeConfig(seq='none', world='terrain')
    with pytest.raises(VslamWeatherError, match='terrain has no roads'):
        config.sequence(WeatherParams(rain=0.5, road_wetness=0.25))
    assert config.sequence(WeatherParams(rain=0.5)).weather.rain == 0.5


def test_camera_processes_auto_follows_the_cpus_the_node_may_use(monkeypatch) -> None:
    def weather(seq_id: str) -> WeatherParams:
        return SimNodeConfig(seq=seq_id).sequence(None).weather

    auto = SimNodeConfig()
    monkeypatch.setattr(sim_module.os, 'sched_getaffinity', lambda pid: {0, 1})
    for seq_id in ('urban_default', 'terrain_default', 'urban_rain_100', 'terrain_dust_100'):
        assert auto.use_camera_processes(weather(seq_id)), seq_id
    monkeypatch.setattr(sim_module.os, 'sched_getaffinity', lambda pid: {3})
    for seq_id in ('urban_default', 'urban_rain_100'):
        assert not auto.use_camera_processes(weather(seq_id)), seq_id
    assert SimNodeConfig(camera_processes='true').use_camera_processes(weather('urban_default'))
    assert not SimNodeConfig(camera_processes='false').use_camera_processes(
        weather('urban_rain_100'))
    with pytest.raises(ParameterError, match="camera_processes: 'yes' is not one of auto"):
        SimNodeConfig(camera_processes='yes')
