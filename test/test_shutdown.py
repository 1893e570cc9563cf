"""Every way a node is stopped keeps the data and exits cleanly (real processes, real DDS).

The signal sequences are the real ones: a terminal's Ctrl-C signals the whole process group,
``ros2 launch`` then sends its own SIGINT to each child (ms later) and SIGTERM 5 s after that;
``docker stop``/Kubernetes/``timeout`` send SIGTERM alone; rclpy can be shut down from inside the
process.  Each run: player (looping, so it is mid-stream when stopped) -> stereo_vo -> recorder,
all in one process group like a launch's children.  Checked after each: exit code 0, no
traceback, the end-of-run lines, and a *complete* bag read back by rosbags and by ``mcap``
(footer, summary, ``metadata.yaml``, every message the recorder says it wrote).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
from test.helpers import check_complete_bag, installed_executable, make_native_sequence
import time
from typing import Callable

import pytest

pytestmark = pytest.mark.dds
VO_ODOM = '/vo/odom:nav_msgs/msg/Odometry'
TOPICS = ['/stereo/left/image_raw', '/stereo/right/image_raw', '/stereo/left/camera_info',
          '/stereo/right/camera_info', '/ground_truth/odom', VO_ODOM]


@pytest.fixture(scope='module')
def sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_native_sequence(tmp_path_factory.mktemp('shutdown') / 'urban_default',
                                frames=20, width=96, height=72, sequence_id='urban_default')


def recorder_stats(out: str) -> dict:
    (line,) = [ln for ln in out.splitlines() if ln.startswith('recorder: stats ')]
    return json.loads(line[len('recorder: stats '):])


def wait_for(what: Callable[[], bool], timeout: float, procs: list[subprocess.Popen],
             why: str) -> None:
    end = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < end, why
        assert all(p.poll() is None for p in procs), [p.returncode for p in procs]
        time.sleep(0.05)


def start_group(commands: list[list[str]], env: dict[str, str], **popen: object
                ) -> list[subprocess.Popen]:
    """Start the commands in one new process group (the first one's pid), like launch's."""
    procs: list[subprocess.Popen] = []
    for argv in commands:
        group = 0 if not procs else procs[0].pid
        procs.append(subprocess.Popen(argv, env=env, text=True, process_group=group,
                                      **popen))  # type: ignore[call-overload]
    return procs


def _killpg(procs: list[subprocess.Popen], sig: int) -> None:
    os.killpg(procs[0].pid, sig)


def _each(procs: list[subprocess.Popen], sig: int) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)


#: The stop sequences under test (name -> what is sent).
SEQUENCES: dict[str, Callable[[list[subprocess.Popen]], None]] = {
    'ctrl_c': lambda procs: _killpg(procs, signal.SIGINT),
    'ctrl_c_under_launch': lambda procs: (_killpg(procs, signal.SIGINT),
                                          _each(procs, signal.SIGINT)),
    'sigint_then_sigterm': lambda procs: (_killpg(procs, signal.SIGINT), time.sleep(0.2),
                                          _each(procs, signal.SIGTERM)),
    'sigterm': lambda procs: _each(procs, signal.SIGTERM),
}


def kill_leftovers(procs: list[subprocess.Popen]) -> None:
    """SIGKILL and reap what a failed test left running (a test's ``finally``)."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def reap(procs: list[subprocess.Popen], timeout: float = 30.0) -> list[tuple[int, str, str]]:
    """Exit code, stdout, stderr of each; SIGKILLs the group if any hangs (and fails)."""
    results = []
    try:
        for p in procs:
            out, err = p.communicate(timeout=timeout)
            results.append((p.returncode, out, err))
    finally:
        if any(p.poll() is None for p in procs):
            os.killpg(procs[0].pid, signal.SIGKILL)
            for p in procs:
                p.communicate(timeout=10)
            pytest.fail('a node did not exit after being stopped')
    return results


@pytest.mark.parametrize('how', list(SEQUENCES))
def test_pipeline_stops_cleanly_and_the_bag_is_complete(
        how: str, sequence: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    bag = tmp_path / 'run_bag'
    commands = [
        [str(installed_executable('recorder')), '--out', str(bag), '--topics', *TOPICS,
         '--flush-interval', '0.2'],
        [str(installed_executable('stereo_vo')), '--tum', str(tmp_path / 'vo.txt')],
        [str(installed_executable('player')), '--path', str(sequence), '--loop',
         '--wait-for-subscribers', '1'],
    ]
    procs = start_group(commands, ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    mcap_file = bag / 'run_bag.mcap'
    # Mid-stream: chunks are on disk (flushed every 0.2 s), the player is still looping.
    wait_for(lambda: mcap_file.exists() and mcap_file.stat().st_size > 200_000, 90.0, procs,
             'nothing recorded')
    SEQUENCES[how](procs)
    (rec, vo, player) = reap(procs)
    for (code, out, err), name in zip((rec, vo, player), ('recorder', 'stereo_vo', 'player')):
        assert code == 0, f'{name} exit {code}: {err[-2000:]}'
        assert 'Traceback' not in out + err, f'{name}: {err[-3000:]}'
    assert 'recorder: arrived' in rec[1] and 'stopped by SIG' in rec[1], rec[1]
    assert 'stereo_vo done' in vo[1] and 'player: urban_default: published' in player[1]
    stats = recorder_stats(rec[1])
    assert sum(stats['arrived'].values()) == sum(stats['written'].values()) > 0
    per_topic = check_complete_bag(bag, written=sum(stats['written'].values()))
    assert per_topic['/stereo/left/image_raw'] >= 5
    assert (tmp_path / 'vo.txt').read_text().endswith('\n')


def test_sim_stops_cleanly_on_ctrl_c_under_launch_and_on_sigterm(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    for how in ('ctrl_c_under_launch', 'sigterm'):
        bag = tmp_path / f'sim_{how}'
        commands = [
            [str(installed_executable('recorder')), '--out', str(bag), '--flush-interval',
             '0.2'],
            [str(installed_executable('sim')), '--ros-args', '-p', 'width:=64', '-p',
             'height:=48', '-p', 'wait_for_subscribers:=1'],
        ]
        procs = start_group(commands, ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        mcap_file = bag / f'{bag.name}.mcap'
        wait_for(lambda: mcap_file.exists() and mcap_file.stat().st_size > 50_000, 120.0,
                 procs, 'nothing recorded from the sim')
        SEQUENCES[how](procs)
        (rec, sim) = reap(procs)
        for (code, out, err), name in zip((rec, sim), ('recorder', 'sim')):
            assert code == 0, f'{how}: {name} exit {code}: {err[-2000:]}'
            assert 'Traceback' not in out + err, f'{how}: {name}: {err[-3000:]}'
        assert 'sim: urban_default: published' in sim[1], sim[1]
        check_complete_bag(bag, written=sum(recorder_stats(rec[1])['written'].values()))


EXTERNAL_SHUTDOWN = """
import sys, threading, time
import rclpy
from vslam_weather_ros.nodes import {module}

def shut_down_later():
    while not rclpy.ok():
        time.sleep(0.05)
    time.sleep({delay})
    rclpy.shutdown()

threading.Thread(target=shut_down_later, daemon=True).start()
sys.exit({module}.main(['{module}', *sys.argv[1:]]))
"""


@pytest.mark.parametrize('module,args', [
    ('recorder', ['--topics', '/ground_truth/odom']), ('stereo_vo', []),
    ('player', ['--loop', '--rate', '1'])])
def test_external_rclpy_shutdown_ends_the_node_cleanly(
        module: str, args: list[str], sequence: Path, tmp_path: Path,
        ros_env: dict[str, str]) -> None:
    if module == 'recorder':
        args = [*args, '--out', str(tmp_path / 'ext_bag')]
    if module == 'player':
        args = [*args, '--path', str(sequence)]
    script = EXTERNAL_SHUTDOWN.format(module=module, delay=2.0)
    done = subprocess.run([sys.executable, '-c', script, *args], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'Traceback' not in done.stdout + done.stderr, done.stderr
    if module == 'recorder':
        assert 'stopped by external shutdown' in done.stdout, done.stdout
        check_complete_bag(tmp_path / 'ext_bag')


def _fill_pipe(write_fd: int) -> int:
    """Fill a pipe through a separate non-blocking description (the child's stays blocking)."""
    fd = os.open(f'/proc/self/fd/{write_fd}', os.O_WRONLY | os.O_NONBLOCK)
    total = 0
    try:
        while True:
            try:
                total += os.write(fd, b'.' * 65536)
            except BlockingIOError:
                return total
    finally:
        os.close(fd)


def test_recorder_whose_output_nobody_reads_still_finishes_and_exits(
        sequence: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Like launch's pipes once the parent stops reading: full stdout/stderr must not hang it."""
    bag = tmp_path / 'unread_bag'
    read_end, write_end = os.pipe()
    try:
        rec = subprocess.Popen([str(installed_executable('recorder')), '--out', str(bag),
                                '--topics', *TOPICS[:5], '--flush-interval', '0.2'],
                               env=ros_env, stdout=write_end, stderr=write_end,
                               process_group=0)
        player = subprocess.Popen([str(installed_executable('player')), '--path',
                                   str(sequence), '--loop', '--wait-for-subscribers', '1'],
                                  env=ros_env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, process_group=rec.pid)
        procs = [rec, player]
        mcap_file = bag / 'unread_bag.mcap'
        wait_for(lambda: mcap_file.exists() and mcap_file.stat().st_size > 200_000, 90.0,
                 procs, 'nothing recorded')
        filled = _fill_pipe(write_end)
        assert filled >= 4096
        SEQUENCES['ctrl_c_under_launch'](procs)
        try:
            rec.wait(timeout=20)
            player.wait(timeout=20)
        finally:
            if rec.poll() is None or player.poll() is None:
                os.killpg(rec.pid, signal.SIGKILL)
                rec.wait(timeout=10)
                player.wait(timeout=10)
                pytest.fail('a node hung on its full output pipe')
    finally:
        os.close(write_end)
    with os.fdopen(read_end, 'rb') as pipe:
        text = pipe.read().decode(errors='replace')
    assert rec.returncode == 0 and 'Traceback' not in text, text[-2000:]
    check_complete_bag(bag)


def _stream_messages(mcap_file: Path) -> int:
    """Messages an unfinished MCAP holds, by the stream reader (which stops at the torn end)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    count = 0
    try:
        for record in StreamReader(str(mcap_file)).records:
            count += isinstance(record, Message)
    except Exception:  # noqa: BLE001 - no footer after SIGKILL: the stream just ends
        pass
    return count


def test_sigkill_leaves_a_bag_that_export_repair_restores(
        sequence: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Only SIGKILL may leave a bag unfinished: ``export --repair`` makes it whole again."""
    bag = tmp_path / 'killed_bag'
    procs = start_group([
        [str(installed_executable('recorder')), '--out', str(bag), '--flush-interval', '0.2',
         '--topics', *TOPICS[:5]],
        [str(installed_executable('player')), '--path', str(sequence), '--loop',
         '--wait-for-subscribers', '1']], ros_env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    mcap_file = bag / 'killed_bag.mcap'
    try:
        wait_for(lambda: mcap_file.exists() and mcap_file.stat().st_size > 300_000, 90.0,
                 procs, 'nothing recorded')
        procs[0].kill()
        procs[0].wait(timeout=10)
        procs[1].send_signal(signal.SIGINT)
        procs[1].wait(timeout=30)
    finally:
        kill_leftovers(procs)
    assert procs[0].returncode == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    on_disk = _stream_messages(mcap_file)
    assert on_disk > 0

    def run(name: str, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(installed_executable(name)), *args], env=ros_env,
                              capture_output=True, text=True, timeout=120)

    # rosbags needs the summary: the torn file is refused in one line that says what to do
    torn = run('player', '--path', str(mcap_file), '--rate', '0')
    assert torn.returncode == 1 and 'export --repair' in torn.stderr, torn.stderr
    assert len(torn.stderr.strip().splitlines()) == 1 and 'Traceback' not in torn.stderr
    repaired = run('export', '--repair', str(bag))
    assert repaired.returncode == 0, repaired.stderr
    assert f'({on_disk} messages on 5 topics)' in repaired.stdout, repaired.stdout
    fixed = tmp_path / 'killed_bag_repaired'
    check_complete_bag(fixed, written=on_disk)
    assert not (bag / 'metadata.yaml').exists()  # the input is left as it was
    played = run('player', '--path', str(fixed), '--rate', '0')
    assert played.returncode == 0 and 'published' in played.stdout, played.stderr
    exported = run('export', '--path', str(fixed), '--to', 'native', '--out', str(tmp_path),
                   '--name', 'from_killed', '--no-progress')
    assert exported.returncode == 0, exported.stderr
    again = run('export', '--repair', str(bag))
    assert again.returncode == 1 and 'exists already' in again.stderr, again.stderr


def test_stop_request_keeps_the_first_signal_and_absorbs_the_rest() -> None:
    from vslam_weather_ros.nodes.runtime import STOP_SIGNALS, StopRequest

    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    stop = StopRequest()
    try:
        assert stop.install()
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGTERM):
            os.kill(os.getpid(), sig)  # a KeyboardInterrupt here would fail the test
            time.sleep(0.01)
        assert stop.requested and stop.reason == 'SIGTERM' and stop.absorbed == 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def test_say_gives_up_on_a_full_pipe_instead_of_hanging() -> None:
    from vslam_weather_ros.nodes.runtime import say

    read_end, write_end = os.pipe()
    with os.fdopen(write_end, 'w') as stream, os.fdopen(read_end, 'rb') as reader:
        _fill_pipe(write_end)
        start = time.monotonic()
        assert not say('recorder: summary', stream, timeout_s=0.3)
        assert time.monotonic() - start < 2.0
        reader.read(65536)
        assert say('recorder: summary', stream, timeout_s=0.3)
        assert os.get_blocking(write_end)  # the shared descriptor is left blocking
