"""``/tf_static`` over real DDS: the player and the sim latch the rig; late subscribers get it.

A subscriber in this process joins only after the node (a separate process) has published, as a
``TransformListener`` started after the camera driver would; it must still receive the one
message, with both transforms.  The expected values are written out here from REP 103 rather
than taken from the code under test: ``base_link`` is x forward, y left, z up; an optical frame
is z forward, x right, y down; the rig's cameras sit ``baseline/2`` left and right of the car
origin, ``mount_height_m`` above it (camera.py), so in ``base_link`` the left camera is at
``(forward, +baseline/2, height)``.
"""

from __future__ import annotations

import signal
import subprocess
from test.helpers import make_native_sequence, running
from test.ros2_tools import require_ros2_cli, ros2_command, run_ros2
import threading
import time
from typing import Iterator

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.sim.simulator import DEFAULT_EPOCH_NS

pytestmark = pytest.mark.dds

try:
    from tf2_msgs.msg import TFMessage
except ImportError as err:  # a PyPI venv whose set-up did not generate it
    raise ImportError(f'tf2_msgs is not importable ({err}): ./scripts/setup generates it into '
                      f'the venv on the PyPI wheels') from err

#: What tf2_ros's TransformListener subscribes /tf_static with.
LISTENER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Optical axes (x right, y down, z forward) as columns in base_link (x fwd, y left, z up).
R_BASE_OPTICAL = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope='module', autouse=True)
def ros_context() -> Iterator[None]:
    rclpy.init()
    yield
    rclpy.try_shutdown()


def _rotation(q: object) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def assert_rig_transforms(msg: TFMessage, rig: StereoRig, stamp_ns: int) -> None:
    by_child = {t.child_frame_id: t for t in msg.transforms}
    assert sorted(by_child) == ['left_camera_optical_frame', 'right_camera_optical_frame']
    for camera, side in (('left', 1.0), ('right', -1.0)):
        tf = by_child[f'{camera}_camera_optical_frame']
        assert tf.header.frame_id == 'base_link'
        assert tf.header.stamp.sec * 10**9 + tf.header.stamp.nanosec == stamp_ns
        t = tf.transform.translation
        np.testing.assert_allclose([t.x, t.y, t.z], [rig.mount_forward_m,
                                                     side * rig.baseline_m / 2,
                                                     rig.mount_height_m], atol=1e-12)
        np.testing.assert_allclose(_rotation(tf.transform.rotation), R_BASE_OPTICAL, atol=1e-12)


class LateListener:
    """Waits for a /tf_static publisher to exist and to have published, then subscribes."""

    def __init__(self) -> None:
        self.node = Node('late_tf_listener')
        self.got: list[TFMessage] = []
        self._event = threading.Event()
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def wait_for_publisher(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.node.count_publishers('/tf_static') > 0:
                return True
            time.sleep(0.05)
        return False

    def subscribe(self) -> None:
        def on_msg(msg: TFMessage) -> None:
            self.got.append(msg)
            self._event.set()
        self.node.create_subscription(TFMessage, '/tf_static', on_msg, LISTENER_QOS)

    def wait(self, timeout: float) -> bool:
        return self._event.wait(timeout)

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


def _late_receive(proc: subprocess.Popen, settle_s: float = 1.0) -> list[TFMessage]:
    listener = LateListener()
    try:
        assert listener.wait_for_publisher(60.0), 'no /tf_static publisher appeared'
        # The node publishes right after creating the publisher; once we see the publisher in
        # the graph, wait a little more so the sample is certainly out before we subscribe.
        time.sleep(settle_s)
        assert proc.poll() is None, 'the node ended before the late subscription'
        listener.subscribe()
        assert listener.wait(20.0), 'late subscriber never got the latched /tf_static'
        time.sleep(0.5)  # a second sample would be a re-publish, not latching
        return list(listener.got)
    finally:
        listener.close()


def _latched_from(executable: str, args: list[str], env: dict) -> list[TFMessage]:
    """Run an installed node, join /tf_static late, stop it (SIGINT), return what came."""
    with running(executable, args, env) as proc:
        got = _late_receive(proc)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    return got


def test_player_latches_the_rig_for_a_late_subscriber(tmp_path, ros_env: dict) -> None:
    seq = make_native_sequence(tmp_path / 'seq', frames=30, width=64, height=48)
    # Looping keeps the player (and so the latched sample) alive while we join late.
    got = _latched_from('player', ['--path', str(seq), '--loop'], ros_env)
    assert len(got) == 1, f'{len(got)} /tf_static messages (want the one latched sample)'
    assert_rig_transforms(got[0], StereoRig.paper(64, 48), 1_700_000_000_000_000_000)


@pytest.mark.render
def test_sim_latches_the_rig_before_anyone_subscribes(ros_env: dict) -> None:
    # wait_for_subscribers holds the frames back (nothing renders); /tf_static is out already.
    args = ['--ros-args', '-p', 'seq:=urban_default', '-p', 'width:=64', '-p', 'height:=48',
            '-p', 'wait_for_subscribers:=1', '-p', 'max_frames:=1']
    got = _latched_from('sim', args, ros_env)
    assert len(got) == 1
    assert_rig_transforms(got[0], StereoRig.paper(64, 48), DEFAULT_EPOCH_NS)


def test_ros2_topic_echo_gets_the_latched_rig(tmp_path, ros_env: dict) -> None:
    """What a user types: ``ros2 topic echo /tf_static`` after the player has started."""
    require_ros2_cli()  # skips without the real tools
    seq = make_native_sequence(tmp_path / 'seq', frames=30, width=64, height=48)
    with running('player', ['--path', str(seq), '--loop'], ros_env) as proc:
        listener = LateListener()
        try:
            assert listener.wait_for_publisher(60.0)
        finally:
            listener.close()
        result = run_ros2('topic', 'echo', '--once', '--no-daemon', '--qos-durability',
                          'transient_local', '--qos-reliability', 'reliable', '/tf_static',
                          'tf2_msgs/msg/TFMessage', timeout=60)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert result.returncode == 0, f'{ros2_command()} topic echo: {result.stderr}'
    assert result.stdout.count('frame_id: base_link') == 2, result.stdout
    assert 'child_frame_id: left_camera_optical_frame' in result.stdout
    assert 'child_frame_id: right_camera_optical_frame' in result.stdout


def test_player_replays_a_bags_own_tf_static_latched(tmp_path, ros_env: dict) -> None:
    """An exported bag carries /tf_static (written by rosbags): the player latches that one."""
    from vslam_weather_ros.export import export, open_source

    seq = make_native_sequence(tmp_path / 'seq', frames=30, width=64, height=48)
    bag = tmp_path / 'seq_bag'
    export(open_source(seq), 'mcap', bag)
    got = _latched_from('player', ['--path', str(bag), '--loop'], ros_env)
    assert len(got) == 1, f'{len(got)} /tf_static messages (want the one latched sample)'
    assert_rig_transforms(got[0], StereoRig.paper(64, 48), 1_700_000_000_000_000_000)


def test_recorder_keeps_the_players_tf_static_and_a_replay_latches_it(
        tmp_path, ros_env: dict) -> None:
    """Default topics record /tf_static with its transient-local QoS, as ``ros2 bag record``."""
    import yaml

    from test.helpers import check_complete_bag, installed_executable

    seq = make_native_sequence(tmp_path / 'seq', frames=10, width=64, height=48)
    bag = tmp_path / 'rec'
    recorder = subprocess.Popen([str(installed_executable('recorder')), '--out', str(bag)],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    try:
        player = subprocess.run([str(installed_executable('player')), '--path', str(seq),
                                 '--wait-for-subscribers', '1'], env=ros_env,
                                capture_output=True, text=True, timeout=120)
        assert player.returncode == 0, player.stderr
        time.sleep(0.5)
    finally:
        recorder.send_signal(signal.SIGINT)
        out, err = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, err
    assert 'subscribed /tf_static [tf2_msgs/msg/TFMessage] reliable transient_local' in err
    assert check_complete_bag(bag)['/tf_static'] == 1
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    (tf,) = [t['topic_metadata'] for t in meta['topics_with_message_count']
             if t['topic_metadata']['name'] == '/tf_static']
    offered = tf['offered_qos_profiles']
    offered = yaml.safe_load(offered) if isinstance(offered, str) else offered
    assert [q['durability'] for q in offered] in (
        [1], ['transient_local']), offered  # rosbag2 writes the enum value
    got = _latched_from('player', ['--path', str(bag), '--loop'], ros_env)
    assert len(got) == 1, f'{len(got)} /tf_static messages (want the one latched sample)'
    assert_rig_transforms(got[0], StereoRig.paper(64, 48), 1_700_000_000_000_000_000)
