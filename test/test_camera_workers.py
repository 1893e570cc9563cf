"""Parallel generation (one process per camera) writes the same bytes as one process."""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
from test.helpers import differing_files, sequence_files

import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import parse_sequence_id
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.generate import generate_sequence, GenerationOptions
from vslam_weather_ros.sim.camera_workers import CameraProcesses
from vslam_weather_ros.sim.simulator import SimConfig

RIG = StereoRig.paper(160, 120)


def _generate(out: Path, seq_id: str, parallel: bool, depth: bool = False) -> Path:
    opts = GenerationOptions(rig=RIG, max_frames=3, camera_processes=parallel,
                             write_depth=depth)
    return generate_sequence(parse_sequence_id(seq_id), out, opts, progress=False).path


@pytest.mark.parametrize('seq_id', ['urban_rain_100', 'terrain_dust_50'])
def test_two_camera_processes_write_the_same_bytes_as_one(tmp_path: Path, seq_id: str) -> None:
    # Rain: 3-D particles drawn per camera; dust: per-pixel attenuation with each depth.
    one = _generate(tmp_path / 'one', seq_id, parallel=False, depth=True)
    two = _generate(tmp_path / 'two', seq_id, parallel=True, depth=True)
    assert len(sequence_files(one)) == 2 + 3 * 4  # 2 tables, 3 frames x 4 PNGs
    different = differing_files(one, two)
    assert not different, f'{seq_id}: files differ between 1 and 2 processes: {different}'
    seq = open_sequence(two)
    left, right = seq.read_images(2)
    assert left.shape == (120, 160, 3) and (left != right).any()  # two cameras, not one twice
    assert seq.read_depth(0) is not None


def test_a_camera_process_that_cannot_build_its_world_is_one_error() -> None:
    with pytest.raises(SceneError, match='camera process 0: .*nowhere'):
        CameraProcesses(SimConfig('nowhere', rig=RIG))


_KILLED_MAIN = """
import os, signal
from dataclasses import replace
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.sim.camera_workers import CameraProcesses
from vslam_weather_ros.sim.simulator import Simulator, SimConfig

if __name__ == '__main__':
    config = SimConfig('urban', rig=StereoRig.paper(160, 120))
    sim = Simulator(replace(config, render=False))
    cameras = CameraProcesses(config)
    for index in range(4):
        cameras.submit(index, sim.state())
    os.kill(os.getpid(), signal.SIGKILL)  # mid-frame: the cameras find their pipe closed
"""


def test_camera_processes_of_a_killed_main_process_exit_without_a_traceback(
        tmp_path: Path) -> None:
    """SIGKILL (the end of launch's escalation) leaves the camera processes a closed pipe to
    answer into: they must end quietly, as after an EOF, not print a traceback each."""
    script = tmp_path / 'killed_main.py'
    script.write_text(_KILLED_MAIN)
    # stderr stays open until the camera processes (which inherit it) have exited too.
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                            timeout=180, cwd=tmp_path)
    assert result.returncode == -signal.SIGKILL
    assert 'Traceback' not in result.stderr, result.stderr
