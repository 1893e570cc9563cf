"""``/tf`` over real DDS: the player and the sim put the ground-truth car in the TF tree.

Each frame's ``/tf`` must hold exactly one transform, ``map`` -> ``base_link``, with the pose
and stamp of the same frame's ``/ground_truth/odom``: from a native folder (built from the
pose), from an exported bag (its recorded ``/tf`` bytes, restamped on the next lap of a loop),
from a bag without ``/tf`` (built from the recorded odometry), and from the sim; ``--no-tf``
publishes none.  The subscriber is reliable with a deep queue, as tf2's TransformListener.
"""

from __future__ import annotations

from pathlib import Path
from test.dds_probe import Probe
from test.helpers import make_native_sequence, running
from test.ros2_tools import require_ros2_cli, ros2_command, run_ros2
from typing import Iterator

from nav_msgs.msg import Odometry
import pytest
import rclpy

from vslam_weather_ros.export import export, open_source
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.ros.messages import msg_to_stamp_ns
from vslam_weather_ros.topics import TOPICS

pytestmark = pytest.mark.dds

try:
    from tf2_msgs.msg import TFMessage
except ImportError as err:  # a PyPI venv whose set-up did not generate it
    raise ImportError(f'tf2_msgs is not importable ({err}): ./scripts/setup generates it into '
                      f'the venv on the PyPI wheels') from err


@pytest.fixture(scope='module', autouse=True)
def ros_context() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


class TfProbe(Probe):
    """Collects /tf and /ground_truth/odom (reliable, deep: as a TransformListener)."""

    def __init__(self) -> None:
        super().__init__({TOPICS.tf: TFMessage, TOPICS.odom: Odometry})

    @property
    def tf(self) -> list[TFMessage]:
        return self.msgs(TOPICS.tf)

    @property
    def odom(self) -> list[Odometry]:
        return self.msgs(TOPICS.odom)

    def wait_for(self, tf: int, odom: int, timeout: float = 30.0) -> None:
        assert self.wait(lambda: self.count(TOPICS.tf) >= tf and self.count(TOPICS.odom) >= odom,
                         timeout), f'{self.count(TOPICS.tf)} /tf and {self.count(TOPICS.odom)} ' \
            'odometry messages'


def _assert_tf_is_the_odometry(tfs: list[TFMessage], odoms: list[Odometry]) -> None:
    assert len(tfs) == len(odoms) > 0
    for tf, odom in zip(tfs, odoms):
        (t,) = tf.transforms
        assert (t.header.frame_id, t.child_frame_id) == ('map', 'base_link')
        assert msg_to_stamp_ns(t.header.stamp) == msg_to_stamp_ns(odom.header.stamp)
        p, o = odom.pose.pose.position, odom.pose.pose.orientation
        tr, q = t.transform.translation, t.transform.rotation
        assert (tr.x, tr.y, tr.z) == (p.x, p.y, p.z)
        assert (q.w, q.x, q.y, q.z) == (o.w, o.x, o.y, o.z)
    stamps = [msg_to_stamp_ns(tf.transforms[0].header.stamp) for tf in tfs]
    assert stamps == sorted(set(stamps)), 'tf2 drops a transform that is not newer'


def _play(args: list[str], env: dict, frames: int) -> TfProbe:
    probe = TfProbe()
    try:
        with running('player', [*args, '--wait-for-subscribers', '1'], env) as proc:
            probe.wait_for(frames, frames)
            if proc.poll() is None:
                proc.terminate()
            _, err = proc.communicate(timeout=30)
            assert proc.returncode in (0, -15), err
    finally:
        probe.close()
    return probe


def test_player_sends_the_poses_of_a_native_folder_on_tf(tmp_path: Path, ros_env: dict) -> None:
    seq = make_native_sequence(tmp_path / 'seq', frames=6, width=32, height=24)
    probe = _play(['--path', str(seq), '--rate', '0'], ros_env, 6)
    _assert_tf_is_the_odometry(probe.tf[:6], probe.odom[:6])
    assert len(probe.tf) == 6


def test_player_replays_a_bags_tf_and_restamps_it_on_the_next_lap(
        tmp_path: Path, ros_env: dict) -> None:
    seq = make_native_sequence(tmp_path / 'seq', frames=4, width=32, height=24)
    export(open_source(seq), 'mcap', tmp_path / 'bag')
    probe = _play(['--path', str(tmp_path / 'bag'), '--loop', '--rate', '4'], ros_env, 9)
    n = min(len(probe.tf), len(probe.odom))
    _assert_tf_is_the_odometry(probe.tf[:n], probe.odom[:n])  # lap 2 shifted like the odometry


def test_player_builds_tf_for_a_bag_recorded_without_it(tmp_path: Path, ros_env: dict) -> None:
    seq = make_native_sequence(tmp_path / 'seq', frames=5, width=32, height=24)
    export(open_source(seq), 'mcap', tmp_path / 'full')
    with bagfmt.open_bag(tmp_path / 'full') as reader, \
            bagfmt.BagWriter(tmp_path / 'no_tf', custom_data=reader.custom_data) as writer:
        for topic, info in reader.topics.items():
            if topic != TOPICS.tf:
                writer.add_topic(topic, info.msgtype, info.qos)
        for m in reader.messages([t for t in reader.topics if t != TOPICS.tf]):
            writer.write(m.topic, m.log_time_ns, m.data)
    probe = _play(['--path', str(tmp_path / 'no_tf'), '--rate', '0'], ros_env, 5)
    _assert_tf_is_the_odometry(probe.tf, probe.odom)


def test_no_tf_publishes_none(tmp_path: Path, ros_env: dict) -> None:
    seq = make_native_sequence(tmp_path / 'seq', frames=30, width=32, height=24)
    probe = TfProbe()
    try:
        with running('player', ['--path', str(seq), '--loop', '--no-tf'], ros_env) as proc:
            probe.wait_for(0, 3)
            assert probe.node.count_publishers(TOPICS.tf) == 0
            assert probe.tf == []
            proc.terminate()
            proc.communicate(timeout=30)
    finally:
        probe.close()


@pytest.mark.render
def test_sim_sends_the_ground_truth_on_tf(ros_env: dict) -> None:
    args = ['--ros-args', '-p', 'seq:=terrain_default', '-p', 'width:=64', '-p', 'height:=48',
            '-p', 'max_frames:=4', '-p', 'wait_for_subscribers:=1', '-p', 'realtime:=false',
            '-p', 'camera_processes:=false']
    probe = TfProbe()
    try:
        with running('sim', args, ros_env) as proc:
            probe.wait_for(4, 4, timeout=120)
            _, err = proc.communicate(timeout=60)
            assert proc.returncode == 0, err
    finally:
        probe.close()
    _assert_tf_is_the_odometry(probe.tf, probe.odom)
    assert probe.odom[-1].pose.pose.position != probe.odom[0].pose.pose.position  # it drives


def test_ros2_topic_echo_shows_the_car_on_tf(tmp_path: Path, ros_env: dict) -> None:
    """What a user types beside the player: ``ros2 topic echo /tf``."""
    require_ros2_cli()  # skips without the real tools
    seq = make_native_sequence(tmp_path / 'seq', frames=30, width=32, height=24)
    with running('player', ['--path', str(seq), '--loop'], ros_env) as proc:
        result = run_ros2('topic', 'echo', '--once', '--no-daemon', '/tf',
                          'tf2_msgs/msg/TFMessage', timeout=60)
        proc.terminate()
        proc.communicate(timeout=30)
    assert result.returncode == 0, f'{ros2_command()} topic echo: {result.stderr}'
    assert 'frame_id: map' in result.stdout and 'child_frame_id: base_link' in result.stdout
