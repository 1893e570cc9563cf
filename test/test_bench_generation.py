"""scripts/bench_generation runs end to end (tiny) and reports rates against its ceiling."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

SCRIPT = Path(__file__).resolve().parents[1] / 'scripts' / 'bench_generation'


def test_bench_generation_smoke(tmp_path: Path) -> None:
    out = tmp_path / 'bench.json'
    done = subprocess.run(
        [sys.executable, str(SCRIPT), '--frames', '7', '--repeats', '1', '--width', '160',
         '--height', '120', '--worlds', 'terrain', '--seqs', 'terrain_dust_100',
         '--json', str(out)], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    row = json.loads(out.read_text())['terrain']
    for key in ('physics', 'raw', 'render', 'generate', 'generate:1proc',
                'generate:terrain_dust_100', 'png_ours_ms', 'png_libpng_ms'):
        assert row[key] > 0, key
    assert 'cpu_ms:generate' in row  # NaN when 7 frames are too few to cancel the set-up
    assert 'x raw' in done.stdout and 'CPU/pair' in done.stdout


def test_bench_generation_rejects_too_few_frames() -> None:
    done = subprocess.run([sys.executable, str(SCRIPT), '--frames', '3'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and '--frames must be >' in done.stderr
