"""The README's CI recipe, run: generate, play_with_slam (it ends by itself), evaluate's gate.

The commands and arguments are the README's (``## CI``), with absolute paths.

Under the real ``ros2 launch`` where the tools exist (``test.ros2_tools``; skipped with the
reason otherwise), and always with the same nodes started directly, so a CI without ``launch``
still covers the flow.  The launch's stop paths are checked too: Ctrl-C of the whole process
group, SIGTERM to ``ros2 launch`` (``timeout``, ``docker stop``: Jazzy's launch then exits and
leaves its children; they stop themselves, ``nodes.runtime``) and ``kill -INT`` of each node.
Every path must leave a complete bag and no traceback.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
from test.helpers import check_complete_bag, installed_executable
from test.ros2_tools import require_ros2_cli, ros2_command
import threading
import time

import pytest

pytestmark = pytest.mark.dds
FRAMES = 45
GATE = ['--fail-above', 'mean=2.0,ate_rmse=1.5', '--min-coverage', '0.9']


@pytest.fixture(scope='module')
def data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp('ci_data')
    done = subprocess.run([str(installed_executable('generate')), '--seq', 'urban_default',
                           '--max-frames', str(FRAMES), '--width', '320', '--height', '240',
                           '--data-root', str(root), '--no-progress'],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return root


def evaluate(root: Path, bag: Path, *gate: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(installed_executable('evaluate')), '--gt', 'urban_default',
                           '--data-root', str(root), '--est', str(bag), '--topic', '/vo/odom',
                           *gate], capture_output=True, text=True, timeout=120)


def check_verdicts(root: Path, bag: Path) -> None:
    """A complete bag with a pose per frame; the gate passes, and fails when it should."""
    per_topic = check_complete_bag(bag)
    assert per_topic['/ground_truth/odom'] == FRAMES and per_topic['/vo/odom'] == FRAMES, \
        per_topic
    passed = evaluate(root, bag, *GATE)
    assert passed.returncode == 0, passed.stdout + passed.stderr
    assert 'gate passed: mean' in passed.stdout
    failed = evaluate(root, bag, '--fail-above', 'mean=0.0001')
    assert failed.returncode == 1
    (line,) = failed.stderr.strip().splitlines()
    assert line.startswith('evaluate: gate failed: mean ') and '> 0.0001 m' in line


def test_ci_flow_with_the_nodes_started_directly(data_root: Path, tmp_path: Path,
                                                 ros_env: dict[str, str]) -> None:
    """What play_with_slam does, without launch: play until the VO is quiet, SIGINT the rest."""
    bag = tmp_path / 'slam_run'
    pipes = {'stdout': subprocess.PIPE, 'stderr': subprocess.PIPE, 'text': True,
             'env': ros_env}
    vo = subprocess.Popen([str(installed_executable('stereo_vo'))], **pipes)
    rec = subprocess.Popen([str(installed_executable('recorder')), '--out', str(bag),
                            '--topics', '/vo/odom', '/ground_truth/odom',
                            '--discovery-timeout', '120', '--start-together'], **pipes)
    try:
        player = subprocess.run([str(installed_executable('player')), '--seq', 'urban_default',
                                 '--data-root', str(data_root), '--rate', '0.5',
                                 '--wait-for-subscribers', '1', '--wait-for-topics',
                                 # as play_with_slam: the recorder too (7 of 45 poses
                                 # recorded without it, under load, 2026-12-21)
                                 '/stereo/left/image_raw,/stereo/right/image_raw,'
                                 '/ground_truth/odom',
                                 # as play_with_slam: stay until the VO's output is quiet
                                 '--settle-topic', '/vo/odom', '--settle-quiet', '2'],
                                capture_output=True, text=True, env=ros_env, timeout=180)
        assert player.returncode == 0, player.stderr
        assert 'settled: /vo/odom quiet for 2 s' in player.stderr, player.stderr
        for proc in (vo, rec):
            proc.send_signal(signal.SIGINT)
        outputs = [proc.communicate(timeout=30) for proc in (vo, rec)]
    finally:
        for proc in (vo, rec):
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
    for proc, (out, err) in zip((vo, rec), outputs):
        assert proc.returncode == 0 and 'Traceback' not in out + err, err
    check_verdicts(data_root, bag)


class Launch:
    """``ros2 launch`` in its own session (a terminal's process group), output collected."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen([*ros2_command(), 'launch', 'vslam_weather_ros', *args],
                                     env=require_ros2_cli(), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def text(self) -> str:
        return ''.join(self.lines)

    def node_pids(self) -> dict[str, int]:
        return {name: int(pid) for name, pid in
                re.findall(r'\[INFO\] \[(\w+)-\d+\]: process started with pid \[(\d+)\]',
                           self.text)}

    def wait(self, timeout: float) -> int:
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
            pytest.fail(f'ros2 launch did not end within {timeout} s:\n{self.text[-3000:]}')
        self._reader.join(timeout=10)
        return code


def _gone(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] == 'Z'
    except OSError:
        return True


def slam_launch(root: Path, bag: Path, rate: str) -> Launch:
    return Launch(['play_with_slam.launch.py', 'seq:=urban_default', f'data_root:={root}',
                   f'out:={bag}', f'rate:={rate}'])


def test_ci_flow_under_ros2_launch_ends_by_itself(data_root: Path, tmp_path: Path) -> None:
    require_ros2_cli()
    bag = tmp_path / 'slam_run'
    launch = slam_launch(data_root, bag, '0.5')
    code = launch.wait(timeout=240)
    text = launch.text
    assert code == 0, text[-3000:]
    assert text.count('process has finished cleanly') == 3, text[-3000:]
    assert 'Traceback' not in text and 'process has died' not in text, text[-3000:]
    check_verdicts(data_root, bag)


@pytest.mark.parametrize('how', ['ctrl_c', 'sigterm_to_launch', 'kill_int_each_node'])
def test_stopping_ros2_launch_leaves_a_complete_bag(how: str, data_root: Path,
                                                    tmp_path: Path) -> None:
    require_ros2_cli()
    bag = tmp_path / 'slam_run'
    launch = slam_launch(data_root, bag, '0.25')  # 45 frames in 6 s: stopped mid-playback
    mcap_file = bag / 'slam_run.mcap'
    end = time.monotonic() + 120
    while not (mcap_file.exists() and mcap_file.stat().st_size > 5000):
        assert time.monotonic() < end and launch.proc.poll() is None, launch.text[-3000:]
        time.sleep(0.1)
    pids = launch.node_pids()
    assert set(pids) == {'player', 'recorder', 'stereo_vo'}, launch.text
    if how == 'ctrl_c':
        os.killpg(launch.proc.pid, signal.SIGINT)
    elif how == 'sigterm_to_launch':
        launch.proc.send_signal(signal.SIGTERM)
    else:
        for name in ('stereo_vo', 'recorder', 'player'):
            os.kill(pids[name], signal.SIGINT)
    code = launch.wait(timeout=60)
    end = time.monotonic() + 20
    while not all(_gone(pid) for pid in pids.values()):
        assert time.monotonic() < end, f'nodes left running after {how}'
        time.sleep(0.1)
    text = launch.text
    assert 'Traceback' not in text, text[-3000:]
    if how != 'sigterm_to_launch':  # Jazzy's launch exits on SIGTERM without its children
        assert code == 0 and text.count('process has finished cleanly') == 3, text[-3000:]
    per_topic = check_complete_bag(bag)
    assert 0 < per_topic['/ground_truth/odom'] <= FRAMES
