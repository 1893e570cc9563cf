"""Scratch folders of SIGKILLed owners are removed by the next owner, live ones never."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

from vslam_weather_ros.slam.workdir import owned_temp_dir, remove_stale


def _killed_owner_dir(parent: Path) -> Path:
    """A real process makes its folder and is SIGKILLed before it can clean up."""
    script = ('import os, signal, sys\n'
              'from vslam_weather_ros.slam.workdir import owned_temp_dir\n'
              'd = owned_temp_dir("scratch_", parent=sys.argv[1])\n'
              'open(os.path.join(d.name, "log"), "w").write("x")\n'
              'print(d.name, flush=True)\n'
              'os.kill(os.getpid(), signal.SIGKILL)\n')
    proc = subprocess.run([sys.executable, '-c', script, str(parent)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = Path(proc.stdout.strip())
    assert left.is_dir() and left.name.startswith('scratch_')
    return left


def test_next_owner_removes_a_killed_owners_folder(tmp_path: Path) -> None:
    left = _killed_owner_dir(tmp_path)
    mine = owned_temp_dir('scratch_', parent=tmp_path)
    assert not left.exists()
    assert Path(mine.name).is_dir() and f'scratch_{os.getpid()}_' in mine.name
    mine.cleanup()


def test_live_owners_and_other_names_are_kept(tmp_path: Path) -> None:
    dead = _killed_owner_dir(tmp_path)
    dead_pid = dead.name.split('_')[1]
    live = tmp_path / f'scratch_{os.getpid()}_abc'
    other_prefix = tmp_path / f'scratchy_{dead_pid}_abc'
    no_pid = tmp_path / 'scratch_old'  # the pid-less names of earlier versions
    a_file = tmp_path / f'scratch_{dead_pid}_file'
    for folder in (live, other_prefix, no_pid):
        folder.mkdir()
    a_file.write_text('x')
    assert remove_stale('scratch_', tmp_path) == [dead]
    assert live.is_dir() and other_prefix.is_dir() and no_pid.is_dir() and a_file.is_file()
