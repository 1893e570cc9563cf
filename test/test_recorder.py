"""The installed ``recorder`` over real DDS: player -> recorder -> MCAP/native, kill -9, bad input.

Publishers are the real ``player`` executable (from a native folder and from a bag) and, for
best-effort and crash tests, an rclpy publisher here sending serialized messages.  Outputs are
checked with independent readers (``mcap`` with CRC validation, rosbags, the native reader).
"""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
from test.helpers import (installed_executable, make_native_sequence, play_when_subscribed,
                          running)
from test.test_shutdown import wait_for
import time
from typing import Iterator

from mcap.stream_reader import StreamReader
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from vslam_weather_ros.export import export, open_source
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.frames import Pose
from vslam_weather_ros.recording.assembler import StereoAssembler
from vslam_weather_ros.recording.session import Recorder, RecorderConfig
from vslam_weather_ros.topics import TOPICS
import yaml

pytestmark = pytest.mark.dds
STREAMS = (TOPICS.left_image, TOPICS.right_image, TOPICS.left_info, TOPICS.right_info,
           TOPICS.odom)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> tuple[int, str, str]:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    return proc.returncode, out, err


def _play(args: list[str], env: dict[str, str], node: Node) -> str:
    return play_when_subscribed([*args, '--rate', '0'], env, node, STREAMS)


def _bag_stamps(bag: Path) -> dict[str, list[int]]:
    with bagfmt.open_bag(bag) as reader:
        out: dict[str, list[int]] = {t: [] for t in reader.topics}
        for m in reader.messages():
            out[m.topic].append(bagfmt.header_stamp_ns(m.data) if m.topic in STREAMS else 0)
    return out


def _wait_drained(seconds: float = 1.0) -> None:
    time.sleep(seconds)  # the last frames may still be in flight between processes


@pytest.fixture()
def ros_node() -> Iterator[Node]:
    rclpy.init()
    node = Node('recorder_test_pub')
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture(scope='module')
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp('rec')
    seq = make_native_sequence(tmp / 'urban_default', frames=6, width=160, height=120,
                               sequence_id='urban_default')
    bag = tmp / 'urban_default_bag'
    export(open_source(seq), 'mcap', bag)
    return seq, bag


def test_player_native_to_recorder_both(source: tuple[Path, Path], tmp_path: Path,
                                        ros_env: dict[str, str], ros_node: Node) -> None:
    seq_path, _ = source
    out = tmp_path / 'run1'
    with running('recorder', ['--out', str(out), '--format', 'both'], ros_env) as rec:
        _play(['--path', str(seq_path)], ros_env, ros_node)
        _wait_drained()
        code, stdout, stderr = _stop(rec)
    assert code == 0, stderr
    assert 'dropped 0 (none)' in stdout and 'native frames written 6' in stdout, stderr
    seq = open_sequence(seq_path)
    stamps = [r.stamp_ns for r in seq.records]
    # MCAP: every published frame, every topic, recorded stamps
    got = _bag_stamps(tmp_path / 'run1_bag')
    for topic in STREAMS:
        assert got[topic] == stamps, topic
    info = yaml.safe_load((tmp_path / 'run1_bag' / 'metadata.yaml').read_text())
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['rosbag2_bagfile_information']['topics_with_message_count']}
    assert all(counts[t] == 6 for t in STREAMS)
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in info['rosbag2_bagfile_information']['topics_with_message_count']}
    assert qos[TOPICS.left_image][0]['reliability'] == 'reliable'
    # native: the source frames, pixel-exact; poses through NED -> FLU -> NED
    rec_seq = open_sequence(out)
    assert [r.stamp_ns for r in rec_seq.records] == stamps
    assert (rec_seq.rig.width, rec_seq.rig.height) == (160, 120)
    for a, b in zip(seq.records, rec_seq.records):
        assert np.allclose(a.T_ned_body.matrix(), b.T_ned_body.matrix(), atol=1e-12)
        for x, y in zip(seq.read_images(a.index), rec_seq.read_images(b.index)):
            assert np.array_equal(x, y)


def test_player_bag_to_recorder_keeps_bytes(source: tuple[Path, Path], tmp_path: Path,
                                            ros_env: dict[str, str], ros_node: Node) -> None:
    """Bag -> player (no decode) -> DDS -> recorder (raw) -> bag: the same serialized bytes."""
    _, bag = source
    out = tmp_path / 'run2'
    with running('recorder', ['--out', str(out), '--compression', 'zstd'], ros_env) as rec:
        _play(['--path', str(bag)], ros_env, ros_node)
        _wait_drained()
        code, stdout, stderr = _stop(rec, signal.SIGTERM)
    assert code == 0, stderr
    with bagfmt.open_bag(bag) as a, bagfmt.open_bag(out) as b:
        for topic in (*STREAMS, '/tf', '/tf_static'):  # the bag's own TF is recorded too
            want = [m.data for m in a.messages([topic])]
            have = [m.data for m in b.messages([topic])]
            assert have == want and want, topic
    # mcap, CRC-validating, reads the zstd chunks
    files = list(out.glob('*.mcap'))
    n = sum(1 for r in StreamReader(str(files[0]), validate_crcs=True).records
            if type(r).__name__ == 'Message')
    assert n == 6 * (len(STREAMS) + 1) + 1  # 6 frames of the streams and /tf; /tf_static


def test_sim_to_recorder_has_every_frame_and_native_equals_generate(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Live sim node -> DDS -> recorder (both): the generator's frames, stamps and poses."""
    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.catalog import parse_sequence_id
    from vslam_weather_ros.generate import generate_sequence, GenerationOptions

    frames = 8
    gen = generate_sequence(parse_sequence_id('urban_default'), tmp_path / 'gen',
                            GenerationOptions(rig=StereoRig.paper(160, 120), max_frames=frames),
                            progress=False).path
    out = tmp_path / 'live'
    sim_args = ['--ros-args', '-p', 'seq:=urban_default', '-p', f'max_frames:={frames}',
                '-p', 'width:=160', '-p', 'height:=120', '-p', 'wait_for_subscribers:=1']
    with running('recorder', ['--out', str(out), '--format', 'both'], ros_env) as rec:
        sim = subprocess.run([str(installed_executable('sim')), *sim_args], env=ros_env,
                             capture_output=True, text=True, timeout=120)
        assert sim.returncode == 0, sim.stderr
        _wait_drained()
        code, stdout, stderr = _stop(rec)
    assert code == 0 and 'dropped 0 (none)' in stdout, stdout + stderr
    want = open_sequence(gen)
    stamps = [r.stamp_ns for r in want.records]
    assert len(stamps) == frames
    got = _bag_stamps(tmp_path / 'live_bag')
    for topic in STREAMS:
        assert got[topic] == stamps, topic
    live = open_sequence(out)
    assert [r.stamp_ns for r in live.records] == stamps
    for a, b in zip(want.records, live.records):
        assert np.allclose(a.T_ned_body.matrix(), b.T_ned_body.matrix(), atol=1e-12)
        for x, y in zip(want.read_images(a.index), live.read_images(b.index)):
            assert np.array_equal(x, y)


def _image_bytes(stamp_ns: int) -> bytes:
    rgb = np.full((120, 160, 3), stamp_ns % 251, np.uint8)
    return bagfmt.serialize(bagfmt.image_message(rgb, stamp_ns, 'left_camera_optical_frame'),
                            bagfmt.IMAGE)


def _wait_subscribed(pub: object, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while pub.get_subscription_count() < 1:  # type: ignore[attr-defined]
        assert time.monotonic() < end, 'recorder never subscribed'
        time.sleep(0.05)


def _odom_bytes(stamp_ns: int) -> bytes:
    pose = Pose(np.array([stamp_ns * 1e-9, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    return bagfmt.serialize(bagfmt.odometry_message(pose, stamp_ns), bagfmt.ODOMETRY)


def test_best_effort_publisher_recorded_and_sigkill_leaves_readable_data(
        tmp_path: Path, ros_env: dict[str, str], ros_node: Node) -> None:
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    pubs = {TOPICS.left_image: ros_node.create_publisher(Image, TOPICS.left_image, qos),
            TOPICS.right_image: ros_node.create_publisher(Image, TOPICS.right_image, qos),
            TOPICS.odom: ros_node.create_publisher(Odometry, TOPICS.odom, qos)}
    out = tmp_path / 'crash'
    args = ['--out', str(out), '--format', 'both', '--chunk-kib', '64', '--flush-interval',
            '0.2', '--topics', ','.join(pubs)]
    stamps_sent = [1_000_000_000 + i * 33_000_000 for i in range(40)]
    with running('recorder', args, ros_env) as rec:
        for pub in pubs.values():
            _wait_subscribed(pub)
        time.sleep(0.5)
        for stamp in stamps_sent:
            pubs[TOPICS.left_image].publish(_image_bytes(stamp))
            pubs[TOPICS.right_image].publish(_image_bytes(stamp))
            pubs[TOPICS.odom].publish(_odom_bytes(stamp))
            time.sleep(0.01)
        time.sleep(1.0)  # > flush interval: everything so far is in complete chunks / lines
        rec.kill()
        rec.wait(timeout=10)
    assert rec.returncode == -signal.SIGKILL
    bag = tmp_path / 'crash_bag'
    assert not (bag / 'metadata.yaml').exists()
    stamps, channels = [], []
    try:
        for record in StreamReader(str(bag / 'crash_bag.mcap'), validate_crcs=True).records:
            if type(record).__name__ == 'Message' and record.channel_id == 1:
                stamps.append(bagfmt.header_stamp_ns(record.data))
            elif type(record).__name__ == 'Channel':
                channels.append(record)
    except Exception:  # noqa: BLE001 - no footer after kill -9: the stream just ends
        pass
    # best effort on localhost loses little; what arrived is on disk, in order
    assert len(stamps) >= 30, stamps
    assert stamps == sorted(stamps) and set(stamps) <= set(stamps_sent)
    assert 'reliability: best_effort' in channels[0].metadata['offered_qos_profiles']
    # native: consistent up to its last line (every listed image is complete and right)
    seq = open_sequence(out)
    assert len(seq) >= 30
    for rec_ in seq.records:
        left, right = seq.read_images(rec_.index)
        assert (left == rec_.stamp_ns % 251).all() and (right == rec_.stamp_ns % 251).all()
        assert rec_.T_ned_body.position[0] == pytest.approx(rec_.stamp_ns * 1e-9)
    # never overwritten: a second recorder on the same name refuses
    again = subprocess.run([str(installed_executable('recorder')), '--out', str(out),
                            '--format', 'both'], env=ros_env, capture_output=True, text=True,
                           timeout=30)
    assert again.returncode == 1
    assert 'exists already' in again.stderr and len(again.stderr.strip().splitlines()) == 1


def _subscribers(node: Node, topic: str) -> set[str]:
    return {info.node_name for info in node.get_subscriptions_info_by_topic(topic)}


def test_start_together_subscribes_no_topic_before_every_topic_has_a_publisher(
        tmp_path: Path, ros_env: dict[str, str], ros_node: Node) -> None:
    """What ``play_with_slam`` relies on: the recorder's /ground_truth/odom subscription, which
    the player waits for, appears only once the SLAM output is subscribed too; with a topic that
    never gets a publisher, the others are subscribed after ``discovery_timeout``, with a warning.
    A recorder without the flag, started at the same time, is the control: it subscribes at once.
    """
    odom = ros_node.create_publisher(Odometry, TOPICS.odom, 10)
    slam_topic, never_topic = '/late_slam/odom', '/never/odom'
    typed = ':nav_msgs/msg/Odometry'

    def recorder(name: str, topics: list[str], *flags: str) -> list[str]:
        return ['--out', str(tmp_path / name), '--topics', *topics, *flags,
                '--ros-args', '-r', f'__node:={name}']

    with running('recorder', recorder('control', [TOPICS.odom, slam_topic + typed]),
                 ros_env) as control, \
            running('recorder', recorder('together', [TOPICS.odom, slam_topic + typed],
                                         '--start-together', '--discovery-timeout', '60'),
                    ros_env) as together, \
            running('recorder', recorder('timed_out', [TOPICS.odom, never_topic + typed],
                                         '--start-together', '--discovery-timeout', '3'),
                    ros_env) as timed_out:
        recorders = [control, together, timed_out]
        wait_for(lambda: {'control', 'timed_out'} <= _subscribers(ros_node, TOPICS.odom), 30,
                 recorders, 'the control recorder, then the timed-out one, should subscribe')
        # the control has subscribed and the timed-out one waited 3 s: 'together' still holds
        assert 'together' not in _subscribers(ros_node, TOPICS.odom)
        ros_node.create_publisher(Odometry, slam_topic, 10)
        wait_for(lambda: 'together' in _subscribers(ros_node, TOPICS.odom) and
                 'together' in _subscribers(ros_node, slam_topic), 30, recorders,
                 'with both publishers up, start_together should subscribe both')
        odom.publish(Odometry())
        outputs = [_stop(proc) for proc in recorders]
    for code, _out, err in outputs:
        assert code == 0 and 'Traceback' not in err, err
    warning = f'start_together: no publisher on {never_topic} in 3 s'
    assert warning in outputs[2][2] and warning not in outputs[1][2]


@pytest.mark.parametrize('case', ['unknown_type', 'unwritable', 'bad_format', 'bad_topics'])
def test_bad_input_one_line(case: str, tmp_path: Path, ros_env: dict[str, str]) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    args, code, text = {
        'unknown_type': (['--out', str(tmp_path / 'o'), '--topics', '/x:foo_msgs/msg/Bar'], 1,
                         "/x: message type 'foo_msgs/msg/Bar' is unknown"),
        'unwritable': (['--out', str(blocker / 'o')], 1, 'does not exist'),
        'bad_format': (['--out', str(tmp_path / 'o'), '--format', 'rosbag1'], 2,
                       'invalid choice'),
        'bad_topics': (['--out', str(tmp_path / 'o'), '--ros-args', '-p', 'topics:=[1, 2]'], 1,
                       'parameter topics: [1, 2]: give a comma-separated string or a list'),
    }[case]
    proc = subprocess.run([str(installed_executable('recorder')), *args], env=ros_env,
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == code, proc.stderr
    assert text in proc.stderr
    if code == 1:
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / 'o').exists()


def test_topics_parameter_as_a_list(tmp_path: Path, ros_env: dict[str, str]) -> None:
    """``topics: [/a, /b]`` in a params file (a string array) works like the string form."""
    params = tmp_path / 'rec.yaml'
    params.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'topics': ['/a:std_msgs/msg/String', '/b:std_msgs/msg/String']}}}))
    proc = subprocess.run([str(installed_executable('recorder')), '--out', str(tmp_path / 'o'),
                           '--duration', '0.3', '--ros-args', '--params-file', str(params)],
                          env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert 'recording 2 topics' in proc.stderr
    assert (tmp_path / 'o' / 'metadata.yaml').is_file()


def test_core_counts_incomplete_frames(tmp_path: Path) -> None:
    """Without DDS: a frame missing its right image is dropped with the reason."""
    rec = Recorder(RecorderConfig(out=tmp_path / 'n', fmt='native'))
    rec.add_topic(TOPICS.left_image, bagfmt.IMAGE)
    rec.add_topic(TOPICS.right_image, bagfmt.IMAGE)
    rec.add_topic(TOPICS.odom, bagfmt.ODOMETRY)
    pose = Pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    for i, stamp in enumerate((100, 200, 300)):
        rec.on_message(TOPICS.left_image, _image_bytes(stamp), i)
        if stamp != 200:
            rec.on_message(TOPICS.right_image, _image_bytes(stamp), i)
        rec.on_message(TOPICS.odom, bagfmt.serialize(bagfmt.odometry_message(pose, stamp),
                                                     bagfmt.ODOMETRY), i)
    stats = rec.close()
    assert stats.frames_written == 2
    assert stats.dropped == {'native: incomplete frame (no right image)': 1}
    assert [r.stamp_ns for r in open_sequence(tmp_path / 'n').records] == [100, 300]


def test_config_yaml_mirrors_recorder_defaults() -> None:
    from dataclasses import fields

    from vslam_weather_ros.nodes.recorder import RecorderParams

    root = Path(__file__).resolve().parents[1]
    params = yaml.safe_load((root / 'config' / 'recorder.yaml').read_text())
    params = params['recorder']['ros__parameters']
    assert params == {f.name: f.default for f in fields(RecorderParams)}


def test_assembler_poses_far_ahead_of_images() -> None:
    """Odometry hundreds of frames ahead of a busy image queue still pairs every frame."""
    asm = StereoAssembler(max_pending_bytes=8 * 2 * 48)
    pose = Pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    img = np.zeros((4, 4, 3), np.uint8)
    out = []
    for stamp in range(300):
        out += asm.add_pose(stamp, pose)
    for stamp in range(300):
        out += asm.add_image('left', stamp, img)
        out += asm.add_image('right', stamp, img)
    asm.finish()
    assert [f.stamp_ns for f in out] == list(range(300))
    assert not asm.stats.dropped
    # images far ahead of their poses: bounded by bytes, oldest incomplete frames go first
    asm = StereoAssembler(max_pending_bytes=8 * 2 * 48)
    for stamp in range(20):
        asm.add_image('left', stamp, img)
        asm.add_image('right', stamp, img)
    late = [f.stamp_ns for s in range(20) for f in asm.add_pose(s, pose)]
    assert late == list(range(12, 20))
    assert asm.stats.dropped == {'native: incomplete frame (no pose)': 12}
