"""scripts/bench_sim: the ROS-free modes end to end (tiny), and interleaved rounds.

The live modes need the built package and DDS; ``test_sim_node`` covers the node itself.
Here ``--rounds`` must run every mode that many times, interleaved, and report the run with
the median pairs/s beside the range of all runs.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
from pathlib import Path
import subprocess
import sys

SCRIPT = Path(__file__).resolve().parents[1] / 'scripts' / 'bench_sim'


def _bench_sim_module():  # noqa: ANN202
    loader = importlib.machinery.SourceFileLoader('bench_sim', str(SCRIPT))
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader('bench_sim', loader))
    loader.exec_module(module)
    return module


def test_rounds_interleave_the_modes_and_report_the_median_run(tmp_path: Path) -> None:
    out = tmp_path / 'bench.json'
    done = subprocess.run(
        [sys.executable, str(SCRIPT), '--seqs', 'urban_default', '--modes',
         'render:2p,generate', '--frames', '3', '--width', '160', '--height', '120',
         '--rounds', '2', '--json', str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    row = json.loads(out.read_text())['urban_default']
    assert set(row) == {'render:2p', 'generate'}
    for mode, got in row.items():
        assert len(got['hz_runs']) == 2 and min(got['hz_runs']) > 0, mode
        assert got['hz'] == min(got['hz_runs'])  # the lower median of two
    assert done.stdout.count('[runs ') == 2


def test_median_run_keeps_one_whole_run() -> None:
    median_run = _bench_sim_module().median_run
    runs = [{'hz': 30.0, 'cpu_ms': 50.0}, {'hz': 10.0, 'cpu_ms': 90.0},
            {'hz': 20.0, 'cpu_ms': 70.0}]
    assert median_run(runs) == {'hz': 20.0, 'cpu_ms': 70.0, 'hz_runs': [30.0, 10.0, 20.0]}
    assert median_run(runs[:1]) == {'hz': 30.0, 'cpu_ms': 50.0}


def test_zero_rounds_is_an_error() -> None:
    done = subprocess.run([sys.executable, str(SCRIPT), '--rounds', '0'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and '--rounds 0' in done.stderr
