"""``source scripts/env.sh`` works in CI scripts (``set -euo pipefail``) and keeps options."""

from __future__ import annotations

from pathlib import Path
import subprocess

ROOT = Path(__file__).resolve().parents[1]


def test_env_sh_under_strict_mode_keeps_the_callers_options() -> None:
    """colcon's setup.bash reads unset variables (COLCON_TRACE): it once failed under set -u."""
    script = ('set -euo pipefail; source scripts/env.sh; '
              'echo "flags=$-"; [[ -o pipefail ]] && echo pipefail; '
              'python -c "import rclpy, vslam_weather_ros; print(\'imports ok\')"')
    done = subprocess.run(['bash', '-c', script], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    flags = done.stdout.split('flags=')[1].split()[0]
    assert 'e' in flags and 'u' in flags, done.stdout
    assert 'pipefail' in done.stdout and 'imports ok' in done.stdout


def test_env_sh_leaves_a_lenient_shell_lenient() -> None:
    done = subprocess.run(['bash', '-c', 'source scripts/env.sh; echo "flags=$-"; '
                           'set -o | grep -E "^(errexit|nounset|pipefail)"'],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert all(line.split()[1] == 'off' for line in done.stdout.splitlines()[1:]), done.stdout
