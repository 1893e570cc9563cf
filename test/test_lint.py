"""Linters as ament packages run them (ament_flake8 / ament_pep257 settings, setup.cfg)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ['vslam_weather_ros', 'test', 'launch', 'setup.py', 'scripts/wheel_interfaces.py',
           'scripts/render_stages.py']


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_flake8() -> None:
    result = _run('flake8', '--config', 'setup.cfg', *TARGETS)
    assert result.returncode == 0, f'flake8 found problems:\n{result.stdout}{result.stderr}'


def test_pep257() -> None:
    # ament_pep257's ignores on the pep257 convention; D401 (imperative mood) is off too because
    # our docstrings say why, not what, and often start with the subject.
    result = _run('pydocstyle', '--convention=pep257',
                  '--add-ignore=D100,D101,D102,D103,D104,D105,D106,D107,D401,D404',
                  'vslam_weather_ros')
    assert result.returncode == 0, f'pydocstyle found problems:\n{result.stdout}{result.stderr}'
