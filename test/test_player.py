"""The installed ``player`` executable over real DDS, checked by an rclpy subscriber here.

Each test writes a tiny sequence (native writer, or an AirSim-style folder by hand), starts
``lib/vslam_weather_ros/player`` found through the ament index as a subprocess, and checks
what arrives: counts, stamps, encodings, pixels, CameraInfo numbers, the NED -> REP-103
odometry, rate scaling, loop, pause/step/resume, and each bad input's line and exit code.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import fields
from pathlib import Path
import re
import signal
import subprocess
from test.dds_probe import Probe, probe
from test.helpers import installed_executable, make_native_sequence, running, textured_image
import time
from typing import Any, Iterator

import cv2
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.frames import body_ned_to_base_flu
from vslam_weather_ros.ros.messages import image_to_numpy, msg_to_stamp_ns, odometry_to_pose
import yaml

pytestmark = pytest.mark.dds
ROOT = Path(__file__).resolve().parents[1]
STREAMS = {'/stereo/left/image_raw': Image, '/stereo/right/image_raw': Image,
           '/stereo/left/camera_info': CameraInfo, '/stereo/right/camera_info': CameraInfo,
           '/ground_truth/odom': Odometry}


@pytest.fixture(scope='module', autouse=True)
def ros_context() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


def player(args: list[str], env: dict[str, str]) -> Any:
    return running('player', args, env)


def finish(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _frame_stamps(p: Probe) -> dict[str, list[int]]:
    return {t: [msg_to_stamp_ns(m.header.stamp) for m in p.msgs(t)] for t in STREAMS}


# --------------------------------------------------------------------------- native playback

def test_plays_a_native_sequence_with_recorded_stamps(tmp_path: Path, ros_env: dict) -> None:
    seq_path = make_native_sequence(tmp_path / 'data' / 'urban_default', frames=10, width=160,
                                    height=120, sequence_id='urban_default')
    seq = open_sequence(seq_path)
    with probe(STREAMS) as p, player(['--seq', 'urban_default', '--data-root',
                                      str(tmp_path / 'data'), '--wait-for-subscribers', '1'],
                                     ros_env) as proc:
        code, out, err = finish(proc)
        assert code == 0, err
        assert p.wait(lambda: all(p.count(t) == 10 for t in STREAMS), 5), \
            {t: p.count(t) for t in STREAMS}
        stamps = _frame_stamps(p)
        lefts, rights = p.msgs('/stereo/left/image_raw'), p.msgs('/stereo/right/image_raw')
        infos = p.msgs('/stereo/left/camera_info'), p.msgs('/stereo/right/camera_info')
        odoms = p.msgs('/ground_truth/odom')
    recorded = [r.stamp_ns for r in seq.records]
    for topic in STREAMS:
        assert stamps[topic] == recorded, topic  # one stamp per frame, the recorded one
    for i in (0, 9):
        rec = seq.records[i]
        for msg, path in ((lefts[i], rec.left_path), (rights[i], rec.right_path)):
            assert (msg.encoding, msg.width, msg.height, msg.step) == ('rgb8', 160, 120, 480)
            expected = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
            np.testing.assert_array_equal(image_to_numpy(msg), expected)
        assert lefts[i].header.frame_id == 'left_camera_optical_frame'
        assert rights[i].header.frame_id == 'right_camera_optical_frame'
        gt = body_ned_to_base_flu(rec.T_ned_body)
        pose = odometry_to_pose(odoms[i])
        np.testing.assert_allclose(pose.position, gt.position, atol=1e-12)
        np.testing.assert_allclose(pose.quat_wxyz, gt.quat_wxyz, atol=1e-12)
        assert (odoms[i].header.frame_id, odoms[i].child_frame_id) == ('map', 'base_link')
    left_info, right_info = infos[0][0], infos[1][0]
    assert (left_info.width, left_info.height) == (160, 120)
    np.testing.assert_allclose(left_info.k, [80, 0, 80, 0, 80, 60, 0, 0, 1])
    np.testing.assert_allclose(right_info.p, [80, 0, 80, -80 * 0.52, 0, 80, 60, 0, 0, 0, 1, 0])
    assert right_info.distortion_model == 'plumb_bob' and not any(right_info.d)
    # NED y grows by 0.01 m a frame -> FLU y shrinks; NED z -0.02/frame (up) -> FLU z +0.02.
    assert odoms[9].pose.pose.position.y == pytest.approx(-0.09)
    assert odoms[9].pose.pose.position.z == pytest.approx(0.18)
    assert 'urban_default: published 10 frames (60 messages)' in out
    assert 'late vs schedule p50' in out
    assert 'tf2_msgs is not installed' in err or 'tf2_msgs' not in err


def test_rate_scales_the_recorded_schedule(tmp_path: Path, ros_env: dict) -> None:
    # 10 Hz recording: 0.9 s from first to last frame at 1x, 0.45 s at 2x.
    seq_path = make_native_sequence(tmp_path / 'seq', frames=10, width=32, height=24,
                                    rate_hz=10.0)
    topic = '/stereo/left/image_raw'
    with probe({topic: Image}) as p, player(['--path', str(seq_path), '--wait-for-subscribers',
                                             '1', '--ros-args', '-p', 'rate:=2'],
                                            ros_env) as proc:
        code, out, err = finish(proc)
        assert code == 0, err
        assert p.wait(lambda: p.count(topic) == 10, 5)
        arrivals = [t for t, _ in p.got[topic]]
    span = arrivals[-1] - arrivals[0]
    assert 0.40 < span < 0.80, f'10 frames at 10 Hz, rate 2 took {span:.3f} s (want ~0.45)'
    gaps = np.diff(arrivals)
    assert gaps.min() > 0.02, 'frames left in bursts, not on the schedule'


def test_airsim_style_folder_with_clock_and_remapping(tmp_path: Path, ros_env: dict) -> None:
    """AirSim's recorder: tabs, CRLF, millisecond stamps, fron_left_<ms>.png, no yaml/csv."""
    root = tmp_path / 'airsim'
    (root / 'images').mkdir(parents=True)
    stamps_ms = [1589212345678, 1589212345711, 1589212345745]
    lines = ['VehicleName\tTimeStamp\tPOS_X\tPOS_Y\tPOS_Z\tQ_W\tQ_X\tQ_Y\tQ_Z\tImageFile']
    for i, ms in enumerate(stamps_ms):
        for cam, seed in (('left', 2 * i), ('right', 2 * i + 1)):
            bgr = cv2.cvtColor(textured_image(120, 160, seed), cv2.COLOR_RGB2BGR)
            cv2.imwrite(str(root / 'images' / f'fron_{cam}_{ms}.png'), bgr)
        lines.append(f'PhysXCar\t{ms}\t{i * 1.0}\t2.0\t-0.5\t0.7071068\t0\t0\t0.7071068\t'
                     f'fron_left_{ms}.png;fron_right_{ms}.png')
    (root / 'airsim_rec.txt').write_text('\r\n'.join(lines) + '\r\n', newline='')
    topics = {'/cam0/image_raw': Image, '/stereo/right/camera_info': CameraInfo,
              '/ground_truth/odom': Odometry, '/clock': Clock}
    with probe(topics) as p, player(['--path', str(root), '--clock', '--wait-for-subscribers',
                                     '1', '--ros-args', '-r',
                                     '/stereo/left/image_raw:=/cam0/image_raw'], ros_env) as proc:
        code, out, err = finish(proc)
        assert code == 0, err
        assert p.wait(lambda: all(p.count(t) == 3 for t in topics), 5), \
            {t: p.count(t) for t in topics}
        images = p.msgs('/cam0/image_raw')
        clocks = [msg_to_stamp_ns(c.clock) for c in p.msgs('/clock')]
        info = p.msgs('/stereo/right/camera_info')[0]
        odom = p.msgs('/ground_truth/odom')[2]
    stamps_ns = [s * 1_000_000 for s in stamps_ms]
    assert [msg_to_stamp_ns(m.header.stamp) for m in images] == stamps_ns
    assert clocks == stamps_ns
    np.testing.assert_array_equal(image_to_numpy(images[1]), textured_image(120, 160, 2))
    # No sequence.yaml: the paper's rig scaled to the 160x120 images.
    np.testing.assert_allclose(info.p, [80, 0, 80, -41.6, 0, 80, 60, 0, 0, 0, 1, 0])
    pose = odometry_to_pose(odom)
    np.testing.assert_allclose(pose.position, [2.0, -2.0, 0.5])
    # NED yaw +90 deg (facing east) is FLU yaw -90 deg: base x points along map -y.
    np.testing.assert_allclose(pose.rotation @ [1, 0, 0], [0, -1, 0], atol=1e-6)
    assert 'published 3 frames (21 messages)' in out  # 5 topics, /tf, /clock; 3 frames


def test_loop_with_window_keeps_stamps_increasing(tmp_path: Path, ros_env: dict) -> None:
    seq_path = make_native_sequence(tmp_path / 'seq', frames=6, width=32, height=24,
                                    rate_hz=10.0)
    recorded = [r.stamp_ns for r in open_sequence(seq_path).records]
    topic = '/stereo/left/image_raw'
    with probe({topic: Image}) as p, player(['--path', str(seq_path), '--loop', '--start',
                                             '0.1', '--duration', '0.2', '--rate', '4',
                                             '--wait-for-subscribers', '1'], ros_env) as proc:
        assert p.wait(lambda: p.count(topic) >= 5, 20), p.count(topic)
        proc.send_signal(signal.SIGINT)
        code, out, err = finish(proc)
        images = p.msgs(topic)[:5]
    assert code == 0, err
    lap = recorded[2] - recorded[1] + int(np.median(np.diff(recorded)))  # window + a step
    stamps = [msg_to_stamp_ns(m.header.stamp) for m in images]
    assert stamps == [recorded[1], recorded[2], recorded[1] + lap, recorded[2] + lap,
                      recorded[1] + 2 * lap]
    # Same pixels every lap: frame 1 is textured_image(seed 2), frame 2 seed 4.
    for msg, seed in zip(images, (2, 4, 2, 4, 2)):
        np.testing.assert_array_equal(image_to_numpy(msg), textured_image(24, 32, seed))
    assert 'published' in out


def _frame_index(msg: Image, count: int) -> int:
    """Which frame of make_native_sequence an image is (left image of frame i has seed 2i)."""
    pixels = image_to_numpy(msg)
    hits = [i for i in range(count) if np.array_equal(
        pixels, textured_image(msg.height, msg.width, 2 * i))]
    assert len(hits) == 1
    return hits[0]


def test_start_paused_step_pause_resume(tmp_path: Path, ros_env: dict) -> None:
    seq_path = make_native_sequence(tmp_path / 'seq', frames=20, width=32, height=24,
                                    rate_hz=10.0)
    topic = '/stereo/left/image_raw'
    before_ns = time.time_ns()
    with probe({topic: Image}, best_effort=True) as p, player(
            ['--path', str(seq_path), '--start-paused', '--restamp', '--qos', 'best_effort',
             '--wait-for-subscribers', '1'], ros_env) as proc:
        first = p.call('/player/step')
        assert first.success and first.message.startswith('published frame 0 '), first.message
        assert p.wait(lambda: p.count(topic) == 1, 5)
        assert p.call('/player/step').message.startswith('published frame 1 ')
        assert p.wait(lambda: p.count(topic) == 2, 5)
        time.sleep(0.3)
        assert p.count(topic) == 2, 'frames left while paused'
        again = p.call('/player/pause')
        assert (again.success, again.message) == (False, 'already paused')
        assert p.call('/player/resume').success
        not_paused = p.call('/player/step')
        assert (not_paused.success, not_paused.message) == (False,
                                                            'not paused; call ~/pause first')
        assert p.call('/player/pause').success
        time.sleep(0.1)
        held = p.count(topic)
        time.sleep(0.4)
        assert p.count(topic) == held < 20, 'frames left while paused'
        assert p.call('/player/resume').success
        code, out, err = finish(proc)
        assert code == 0, err
        assert p.wait(lambda: p.count(topic) == 20, 5), p.count(topic)
        images = p.msgs(topic)
    after_ns = time.time_ns()
    assert [_frame_index(m, 20) for m in images] == list(range(20))  # none skipped or repeated
    stamps = [msg_to_stamp_ns(m.header.stamp) for m in images]
    assert before_ns < stamps[0] and stamps[-1] < after_ns, 'restamp uses the wall clock'
    assert np.all(np.diff(stamps) > 0)
    assert 'published 20 frames' in out


# ------------------------------------------------------------------------------- bad inputs

def _bad_inputs(tmp: Path) -> dict[str, tuple[list[str], int, str]]:
    """name -> (arguments, exit code, regex the one error line must match)."""
    empty = tmp / 'empty_root'
    empty.mkdir()
    good = make_native_sequence(tmp / 'good', frames=3, width=32, height=24)
    missing = make_native_sequence(tmp / 'missing', frames=3, width=32, height=24)
    victim = sorted((missing / 'images').iterdir())[2]
    victim.unlink()
    corrupt = make_native_sequence(tmp / 'corrupt', frames=3, width=32, height=24)
    broken = sorted((corrupt / 'images').iterdir())[-1]
    broken.write_bytes(b'not a png')
    junk = tmp / 'junk'
    junk.mkdir()
    (junk / 'readme.txt').write_text('hello')
    return {
        'not present': (['--seq', 'urban_fog_50', '--data-root', str(empty)], 1,
                        rf"'urban_fog_50' not found under {empty} .*present: nothing.*"
                        r'generate --seq urban_fog_50'),
        'not in catalog': (['--seq', 'urban_fog_30', '--data-root', str(empty)], 1,
                           r"'urban_fog_30' is not in the catalog; valid ids: .*urban_default"),
        'escapes root': (['--seq', '../etc', '--data-root', str(empty)], 1,
                         r"'\.\./etc' is not a plain name"),
        'not a sequence': (['--path', str(junk)], 1,
                           r'neither a native sequence .*contains: readme.txt'),
        'missing image': (['--path', str(missing)], 1, rf'image .*{victim.name} is missing'),
        'corrupt image': (['--path', str(corrupt), '--rate', '0'], 1,
                          rf'{broken.name}: not a decodable image'),
        'empty window': (['--path', str(good), '--start', '100'], 1,
                         r'start=100.0 s, duration=0.0 s select no frame'),
        'nothing to play': ([], 1, r'nothing to play: give --seq ID or --path DIR'),
        'bad qos parameter': (['--path', str(good), '--ros-args', '-p', 'qos:=fast'], 1,
                              r"parameter qos: 'fast' is not a QoS reliability"),
        'bad parameter type': (['--path', str(good), '--ros-args', '-p', 'loop:=maybe'], 1,
                               r"parameter loop: 'maybe' is not a bool"),
        'negative rate flag': (['--path', str(good), '--rate', '-1'], 2,
                               r"argument --rate: '-1' must be a finite number >= 0"),
        'bad qos flag': (['--path', str(good), '--qos', 'fast'], 2,
                         r"argument --qos: invalid choice: 'fast'"),
        'both seq and path': (['--path', str(good), '--seq', 'urban_default'], 2,
                              r'argument --seq: not allowed with argument --path'),
        'flags inside ros-args': (['--ros-args', '-p', 'loop:=true', '--path', str(good)], 2,
                                  r"unknown ROS arguments \['--path'.*end --ros-args with --"),
        'zero settle quiet': (['--path', str(good), '--settle-quiet', '0'], 1,
                              r'parameter settle_quiet: 0.0 must be a finite number > 0'),
    }


@pytest.fixture(scope='module')
def bad_runs(tmp_path_factory: pytest.TempPathFactory, ros_env: dict) -> dict[str, Any]:
    """Every bad input run at once (each is a short-lived process): name -> (code, out, err)."""
    cases = _bad_inputs(tmp_path_factory.mktemp('bad'))
    assert sorted(cases) == sorted(BAD_NAMES)
    exe = str(installed_executable('player'))

    def run(args: list[str]) -> tuple[int, str, str]:
        done = subprocess.run([exe, *args], env=ros_env, capture_output=True, text=True,
                              timeout=60)
        return done.returncode, done.stdout, done.stderr

    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(run, args) for name, (args, _, _) in cases.items()}
        return {name: (cases[name], f.result()) for name, f in futures.items()}


BAD_NAMES = ['not present', 'not in catalog', 'escapes root', 'not a sequence', 'missing image',
             'corrupt image', 'empty window', 'nothing to play', 'bad qos parameter',
             'bad parameter type', 'negative rate flag', 'bad qos flag', 'both seq and path',
             'flags inside ros-args', 'zero settle quiet']


@pytest.mark.parametrize('name', BAD_NAMES)
def test_bad_input_gives_one_line_and_exit_code(name: str, bad_runs: dict) -> None:
    (_, want_code, pattern), (code, _out, err) = bad_runs[name]
    assert 'Traceback' not in err, err
    errors = [line for line in err.splitlines() if 'error:' in line]
    assert len(errors) == 1, err
    assert re.search(pattern, errors[0]), errors[0]
    assert code == want_code, err


# ------------------------------------------------------------------------ settle after playback

@pytest.mark.parametrize('ending', ['quiet', 'timeout'])
def test_settle_topic_keeps_the_player_until_the_consumer_is_quiet(
        ending: str, tmp_path: Path, ros_env: dict) -> None:
    """After its last frame the player stays while a consumer (here: this test, as a SLAM node
    working off its queue) still publishes on ``--settle-topic``, and exits ``--settle-quiet``
    after its last message; or at ``--settle-timeout`` if the consumer never stops."""
    seq = make_native_sequence(tmp_path / 'seq', frames=6, width=64, height=48)
    quiet_s, timeout_s, burst_s = (1.5, 30.0, 2.0) if ending == 'quiet' else (1.5, 1.0, 6.0)
    node = Node('settle_consumer')
    slam = node.create_publisher(Odometry, '/slam/odom', 10)
    try:
        with player(['--path', str(seq), '--rate', '0', '--wait-for-subscribers', '1',
                     '--settle-topic', '/slam/odom', '--settle-quiet', str(quiet_s),
                     '--settle-timeout', str(timeout_s)], ros_env) as proc:
            end = time.monotonic() + 30
            while slam.get_subscription_count() < 1:  # the player watches the topic
                assert time.monotonic() < end and proc.poll() is None, 'never watched'
                time.sleep(0.05)
            with probe({'/ground_truth/odom': Odometry}) as p:
                assert p.wait(lambda: p.count('/ground_truth/odom') == 6), 'no playback'
                burst_end = time.monotonic() + burst_s
                while time.monotonic() < burst_end and proc.poll() is None:
                    slam.publish(Odometry())
                    last_sent = time.monotonic()
                    time.sleep(0.1)
                code, _out, err = finish(proc)
                exited = time.monotonic()
    finally:
        node.destroy_node()
    assert code == 0, err
    (line,) = [x for x in err.splitlines() if 'settled: /slam/odom' in x]
    if ending == 'quiet':
        assert f'quiet for {quiet_s:g} s' in line, line
        assert quiet_s - 0.3 <= exited - last_sent <= quiet_s + 5.0, (exited - last_sent, line)
        since = int(re.search(r'\((\d+) messages since', line).group(1))
        assert since >= 10, line
    else:
        assert f'still busy at the {timeout_s:g} s limit' in line, line
        assert exited < burst_end, 'the player should have given up while the topic was busy'


# ------------------------------------------------------------------------ listing, config

def test_list_shows_catalog_and_local_sequences(tmp_path: Path, ros_env: dict) -> None:
    root = tmp_path / 'root'
    make_native_sequence(root / 'urban_fog_50', frames=1, width=32, height=24)
    make_native_sequence(root / 'my_run', frames=1, width=32, height=24)
    env = dict(ros_env, VSLAM_WEATHER_DATA=str(root))
    done = subprocess.run([str(installed_executable('player')), '--list'], env=env,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f'data root: {root} ($VSLAM_WEATHER_DATA)'
    rows = {line.split()[0]: line.split()[1:] for line in lines[2:-1]}
    assert len(rows) == 37  # the 36 ids and one custom sequence
    assert rows['urban_fog_50'] == ['urban', 'native', str(root / 'urban_fog_50')]
    assert rows['terrain_dust_100'] == ['terrain', '-']
    assert rows['my_run'] == ['custom', 'native', str(root / 'my_run')]
    assert lines[-1].startswith('1/36 catalog sequences present, 1 others')


def test_catalog_alias_finds_the_canonical_folder(tmp_path: Path, ros_env: dict) -> None:
    """``urban_snow_0`` is ``urban_snow`` (road cover 0 % is the default level)."""
    make_native_sequence(tmp_path / 'urban_snow', frames=2, width=32, height=24,
                         sequence_id='urban_snow')
    done = subprocess.run([str(installed_executable('player')), '--seq', 'urban_snow_0',
                           '--data-root', str(tmp_path), '--rate', '0'], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'urban_snow: published 2 frames (12 messages)' in done.stdout


def test_params_file_and_flag_precedence(tmp_path: Path, ros_env: dict) -> None:
    """config/player.yaml loads as a ROS params file; -p beats it; a flag beats -p."""
    seq = make_native_sequence(tmp_path / 'seq', frames=4, width=32, height=24)
    exe = str(installed_executable('player'))
    runs = {
        'params file + -p': [exe, '--ros-args', '--params-file', str(ROOT / 'config' /
                             'player.yaml'), '-p', f'path:={seq}', '-p', 'rate:=0.0'],
        # rate 0.01 would take 10 s for these 4 frames; the flag makes it unlimited.
        'flag beats -p': [exe, '--rate', '0', '--ros-args', '-p', f'path:={seq}', '-p',
                          'rate:=0.01'],
    }
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {k: pool.submit(subprocess.run, cmd, env=ros_env, capture_output=True,
                                  text=True, timeout=60) for k, cmd in runs.items()}
        done = {k: f.result() for k, f in futures.items()}
    for name, result in done.items():
        assert result.returncode == 0, (name, result.stderr)
        assert 'published 4 frames (24 messages)' in result.stdout, name
        assert 'at max rate' in result.stderr and 'no paced frames' in result.stdout, name


def test_config_yaml_mirrors_player_defaults() -> None:
    from vslam_weather_ros.nodes.player import PlayerConfig

    params = yaml.safe_load((ROOT / 'config' / 'player.yaml').read_text())
    params = params['player']['ros__parameters']
    assert params == {f.name: f.default for f in fields(PlayerConfig)}


def test_every_waiting_parameter_has_its_flag() -> None:
    """play_with_slam makes the player wait for the recorder's topic too (``wait_for_topics``);
    a CI script starting the nodes directly needs the same from the command line."""
    from vslam_weather_ros.nodes.player import build_parser, cli_overrides

    args = build_parser().parse_args(['--seq', 'x', '--wait-for-subscribers', '1',
                                      '--wait-for-topics', '/ground_truth/odom'])
    given = {p.name: p.value for p in cli_overrides(args)}
    assert given['wait_for_subscribers'] == 1
    assert given['wait_for_topics'] == '/ground_truth/odom'
