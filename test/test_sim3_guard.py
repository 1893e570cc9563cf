"""The Sim3 abort guard: built and cached, and against the real ORB-SLAM3 library it turns the
abort our whole-route runs died of into a skipped sample, and changes nothing else.

The sample below is the one a guarded urban_rain_100 run logged (2026-12-21): the current
keyframe's three matches name one map point (no spread), which ORB-SLAM3 1.0's
``Sim3Solver::ComputeSim3`` turns into a NaN rotation and ``abort()``.  It is fed to the
library's own function through ctypes, with and without the guard preloaded, each time in a
fresh interpreter (the unguarded one dies).
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

from vslam_weather_ros.slam import sim3_guard
from vslam_weather_ros.slam.orbslam3_log import log_events
from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available

needs_cc = pytest.mark.skipif(not (os.environ.get('CC') or shutil.which('cc')),
                              reason='no C compiler (cc) to build the guard')
needs_orbslam3 = pytest.mark.skipif(orbslam3_available() is not None,
                                    reason=orbslam3_available() or '')

ONE_POINT_THRICE = [-19.7372055, -7.31881714, 25.6153011] * 3
THREE_POINTS = [-9.62869358, -4.76519966, 24.0072021, 13.0799065, -8.27538776, 45.8474197,
                -16.5615063, -6.17164946, 17.3366852]

CALL_COMPUTE_SIM3 = textwrap.dedent("""
    import ctypes, glob, json, os, sys
    import orbslam3
    libs = os.path.join(os.path.dirname(orbslam3.__file__), '..', 'orbslam3_python.libs')
    library = ctypes.CDLL(glob.glob(os.path.join(libs, 'libORB_SLAM3-*.so'))[0])
    # the global scope finds the preloaded guard first, as ORB-SLAM3's own PLT call does
    scope = ctypes.CDLL(None) if os.environ.get('LD_PRELOAD') else library
    compute = getattr(scope, '_ZN9ORB_SLAM310Sim3Solver11ComputeSim3ERN5Eigen'
                             '6MatrixIfLi3ELi3ELi0ELi3ELi3EEES4_')
    compute.restype = None
    solver = ctypes.create_string_buffer(1 << 16)  # stands in for a Sim3Solver: zeroed members
    p1, p2 = ((ctypes.c_float * 9)(*json.loads(arg)) for arg in sys.argv[1:3])
    compute(solver, p1, p2)
    print('returned')
""")


def _compute_sim3(p1: list[float], p2: list[float], guard: Path | None
                  ) -> subprocess.CompletedProcess[str]:
    import json

    env = sim3_guard.preload_env(guard) if guard else {
        k: v for k, v in os.environ.items() if k != 'LD_PRELOAD'}
    return subprocess.run([sys.executable, '-c', CALL_COMPUTE_SIM3, json.dumps(p1),
                           json.dumps(p2)], capture_output=True, text=True, env=env, timeout=60)


@pytest.fixture(scope='module')
def guard(tmp_path_factory: pytest.TempPathFactory) -> Path:
    build = sim3_guard.build_guard(tmp_path_factory.mktemp('guard'))
    assert build.path is not None, build.reason
    return build.path


@needs_cc
def test_the_guard_is_built_once_per_source(guard: Path) -> None:
    assert guard.name == sim3_guard.library_name()
    built = guard.stat().st_mtime_ns
    again = sim3_guard.build_guard(guard.parent)
    assert again.path == guard and guard.stat().st_mtime_ns == built
    assert not [p for p in guard.parent.iterdir() if p != guard], 'no partial file left'
    symbols = subprocess.run(['nm', '-D', '--defined-only', str(guard)], capture_output=True,
                             text=True).stdout if shutil.which('nm') else ''
    if symbols:
        assert ' abort' in symbols and 'Sim3Solver11ComputeSim3' in symbols, symbols


def test_a_missing_compiler_is_a_reason_not_a_failure(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('CC', str(tmp_path / 'no-such-cc'))
    build = sim3_guard.build_guard(tmp_path / 'cache')
    assert build.path is None and 'no-such-cc' in build.reason, build
    assert not list((tmp_path / 'cache').glob('*')), 'nothing half-built in the cache'


def test_preload_env_puts_the_guard_first() -> None:
    env = sim3_guard.preload_env(Path('/x/guard.so'), {'LD_PRELOAD': '/y/other.so', 'A': '1'})
    assert env == {'LD_PRELOAD': '/x/guard.so /y/other.so', 'A': '1'}
    assert sim3_guard.preload_env(Path('/x/guard.so'), {})['LD_PRELOAD'] == '/x/guard.so'


@needs_cc
@needs_orbslam3
def test_the_real_library_aborts_on_a_one_point_sample_and_the_guard_skips_it(
        guard: Path) -> None:
    plain = _compute_sim3(ONE_POINT_THRICE, THREE_POINTS, None)
    assert plain.returncode == -signal.SIGABRT, (plain.returncode, plain.stderr[-500:])
    assert 'SO3::exp failed' in plain.stdout + plain.stderr
    guarded = _compute_sim3(ONE_POINT_THRICE, THREE_POINTS, guard)
    assert guarded.returncode == 0 and 'returned' in guarded.stdout, guarded.stderr[-1000:]
    assert guarded.stderr.count(sim3_guard.RESCUE_LINE) == 1, guarded.stderr
    assert 'spread 0 m' in guarded.stderr


@needs_cc
@needs_orbslam3
def test_a_sample_that_does_not_abort_runs_the_original_untouched(guard: Path) -> None:
    guarded = _compute_sim3(THREE_POINTS, THREE_POINTS[3:] + THREE_POINTS[:3], guard)
    assert guarded.returncode == 0 and 'returned' in guarded.stdout, guarded.stderr[-1000:]
    assert '[sim3_guard]' not in guarded.stderr


def test_rescues_are_counted_from_the_log(tmp_path: Path) -> None:
    log = tmp_path / 'orbslam3.log'
    log.write_text('Creation of new map with id: 0\n'
                   f'{sim3_guard.RESCUE_LINE}: degenerate sample (spread 0 m / 24.3 m) skipped\n'
                   '*Loop detected\n'
                   f'{sim3_guard.RESCUE_LINE}: degenerate sample (spread 0 m / 47.2 m) skipped\n')
    assert log_events(log) == {'new_maps': 0, 'loops': 1, 'merges': 0, 'resets': 0,
                               'sim3_rescues': 2}


@needs_cc
def test_any_other_abort_is_still_an_abort_with_its_call_stack(guard: Path) -> None:
    """The guard replaces abort() for the whole child: outside ComputeSim3 it must end the
    process as before (SIGABRT, which the runner reports as a crash) and say where from."""
    res = subprocess.run([sys.executable, '-c', 'import os; os.abort()'], capture_output=True,
                         text=True, env=sim3_guard.preload_env(guard), timeout=60)
    assert res.returncode == -signal.SIGABRT, (res.returncode, res.stderr)
    assert '[sim3_guard] abort outside ComputeSim3, called from:' in res.stderr
    assert 'abort' in res.stderr.split('called from:', 1)[1]
