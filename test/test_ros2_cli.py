"""The real ``ros2`` CLI loads every launch file and runs every executable (skips without it).

``test_launch_files.py`` checks the same files as syntax trees for CI, which has no ros2cli; here
``ros2 launch`` really builds each description (launch_ros imported, substitutions parsed,
included files found through the ament index) and ``ros2 run`` really finds and starts each
executable of the installed package.
"""

from __future__ import annotations

from pathlib import Path
import re
import subprocess
from test.helpers import make_native_sequence
from test.ros2_tools import require_ros2_cli, ros2_command, run_ros2
from test.test_launch_files import LAUNCH_DIR, LaunchFile, ROOT, setup_executables

import pytest

LAUNCH_FILES = sorted(p.name for p in LAUNCH_DIR.glob('*.launch.py'))
_SHOWN_ARGUMENT = re.compile(r"^    '(\w+)':\n(?:        .*\n)*?        \(default: '(.*)'\)$",
                             re.MULTILINE)


@pytest.mark.parametrize('name', LAUNCH_FILES)
def test_launch_file_shows_its_arguments(name: str) -> None:
    result = run_ros2('launch', 'vslam_weather_ros', name, '--show-args', timeout=120)
    assert result.returncode == 0, f'ros2 launch {name} --show-args:\n{result.stderr}'
    shown = dict(_SHOWN_ARGUMENT.findall(result.stdout))
    declared = LaunchFile.read(LAUNCH_DIR / name).arguments
    assert declared, f'{name} declares no arguments?'
    missing = set(declared) - set(shown)
    assert not missing, f'{name}: declared but not shown by ros2 launch: {sorted(missing)}'
    for argument, default in declared.items():
        if isinstance(default, str) and default.startswith(str(ROOT)):
            # The syntax tree maps the package share onto the checkout; ros2 launch names the
            # installed share: the path inside the package must agree.
            inside = Path(default).relative_to(ROOT)
            assert shown[argument].endswith(f'/vslam_weather_ros/{inside}'), argument
        elif isinstance(default, str):
            assert shown[argument] == default, f'{name}: {argument} default'


@pytest.mark.parametrize('executable', sorted(setup_executables()))
def test_ros2_run_help(executable: str) -> None:
    result = run_ros2('run', 'vslam_weather_ros', executable, '--help', timeout=120)
    assert result.returncode == 0, f'ros2 run {executable} --help:\n{result.stderr}'
    assert result.stdout.startswith(f'usage: {executable}'), result.stdout[:200]


def assert_launch_ended_cleanly(result: subprocess.CompletedProcess, node: str,
                                frames: int) -> None:
    """A launch of one node that published ``frames`` frames and ended by itself, quietly."""
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert f'published {frames} frames' in output, output
    assert re.search(rf'\[{node}-1\]: process has finished cleanly', output), output
    assert 'Traceback' not in output and 'tf2_msgs is not installed' not in output, output


def test_play_launch_plays_a_sequence_and_ends(tmp_path: Path) -> None:
    env = require_ros2_cli()
    make_native_sequence(tmp_path / 'cli_seq', frames=12, sequence_id='cli_seq')
    result = subprocess.run([*ros2_command(), 'launch', 'vslam_weather_ros', 'play.launch.py',
                             f'path:={tmp_path / "cli_seq"}', 'rate:=0'], env=env,
                            capture_output=True, text=True, timeout=180)
    assert_launch_ended_cleanly(result, 'player', 12)


@pytest.mark.render
def test_sim_launch_renders_and_ends() -> None:
    result = run_ros2('launch', 'vslam_weather_ros', 'sim.launch.py', 'width:=64', 'height:=48',
                      'max_frames:=3', timeout=180)
    assert_launch_ended_cleanly(result, 'sim', 3)


@pytest.mark.render
def test_record_launch_with_a_finite_sim_ends_by_itself(tmp_path: Path) -> None:
    """``record.launch.py source:=sim`` ends after the sim's last frame, with a complete bag."""
    from test.helpers import check_complete_bag

    out = tmp_path / 'rec_sim'
    result = run_ros2('launch', 'vslam_weather_ros', 'record.launch.py', 'source:=sim',
                      'max_frames:=3', f'out:={out}', 'settle_s:=0.5', timeout=180)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert 'published 3 frames' in output and 'Traceback' not in output, output
    per_topic = check_complete_bag(out)
    assert per_topic['/stereo/left/image_raw'] == 3 and per_topic['/tf_static'] == 1, per_topic


def test_record_launch_ends_with_an_error_when_the_recorder_dies(tmp_path: Path) -> None:
    """A bad ``out:=`` kills the recorder at start; the player must not wait for it forever."""
    env = {**require_ros2_cli(), 'VSLAM_WEATHER_DATA': str(tmp_path)}
    make_native_sequence(tmp_path / 'urban_default', frames=5, width=64, height=48)
    result = subprocess.run(
        [*ros2_command(), 'launch', 'vslam_weather_ros', 'record.launch.py', 'source:=player',
         f'out:={tmp_path / "missing" / "x"}'], env=env, capture_output=True, text=True,
        timeout=90)
    output = result.stdout + result.stderr
    assert result.returncode == 1, output
    assert 'recorder: error: cannot record to' in output, output
    assert 'recorder-1 exited with code 1' in output and 'Traceback' not in output, output
    assert re.search(r'\[player-2\]: process has finished cleanly', output), output
