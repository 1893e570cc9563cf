"""ORB-SLAM3 as a back-end: our vocabulary, tracking accuracy, crashes, the node over DDS.

The vocabulary tests need only numpy and MuJoCo.  The others run the real ORB-SLAM3
(``orbslam3-python``, GPL-3, installed by ``./scripts/setup --with-orbslam3`` and by
``./scripts/test``) and skip with that reason where it is missing.  One small vocabulary (k=8,
L=3, from a few renders of world seed 1) and one short generated ``urban_default`` (seed 0,
400x300) serve them all, to keep the module near a minute on two cores.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
from test.helpers import check_complete_bag, installed_executable
from test.ros2_tools import require_ros2_cli, ros2_command
from test.test_shutdown import (EXTERNAL_SHUTDOWN, kill_leftovers, SEQUENCES, start_group,
                                wait_for)
import textwrap
import time

import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.evaluation.trajectory import (
    optical_to_base, read_native_ground_truth, Trajectory, write_tum)
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.frames import Pose, R_FRD_OPTICAL
from vslam_weather_ros.slam import vocabulary as voc
from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available

needs_orbslam3 = pytest.mark.skipif(orbslam3_available() is not None,
                                    reason=orbslam3_available() or '')
SMALL = voc.VocabularyParams(k=8, levels=3, worlds=('urban',), pairs_per_world=6, width=800,
                             height=600)
FRAMES = 90
SIZE = (400, 300)
#: Frames tracked before a loss: enough keyframes (>= 10) for a new map rather than a reset.
TRACKED_FIRST = 80


@pytest.fixture(scope='module')
def small_vocabulary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return voc.train(SMALL, tmp_path_factory.mktemp('voc') / 'voc.txt').path


@pytest.fixture(scope='module')
def sequence(tmp_path_factory: pytest.TempPathFactory, ros_env: dict[str, str]) -> Path:
    root = tmp_path_factory.mktemp('seq')
    res = subprocess.run([str(installed_executable('generate')), '--seq', 'urban_default',
                          '--out', str(root), '--max-frames', str(FRAMES), '--width',
                          str(SIZE[0]), '--height', str(SIZE[1]), '--no-progress'],
                         capture_output=True, text=True, env=ros_env, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return root / 'urban_default'


# --------------------------------------------------------------------------- vocabulary

def test_hamming_and_majority_match_the_definitions() -> None:
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (7, 32), dtype=np.uint8)
    want = np.array([[sum(bin(int(x) ^ int(y)).count('1') for x, y in zip(r, c)) for c in b]
                     for r in a])
    assert np.array_equal(voc.hamming(voc._as_words(a), voc._as_words(b)), want)
    bits = np.unpackbits(a[:5], axis=1)  # 5 members: a bit needs >= 3 of them
    assert np.array_equal(np.unpackbits(voc.majority(a[:5])), (bits.sum(0) >= 3).astype(int))
    even = np.unpackbits(a[:4], axis=1)  # 4 members: 2 of them suffice (DBoW2 rounds up)
    assert np.array_equal(np.unpackbits(voc.majority(a[:4])), (even.sum(0) >= 2).astype(int))


def test_small_vocabulary_file_format(small_vocabulary: Path) -> None:
    text = small_vocabulary.read_text()
    assert text.split('\n', 1)[0] == '8 3 0 0'
    assert not text.endswith('\n'), 'ORB-SLAM would read an empty last line as a node'
    info = voc.read_vocabulary(small_vocabulary)
    assert info.nodes <= voc.expected_node_bound(8, 3)
    assert 0.8 * 8 ** 3 <= info.words <= 8 ** 3
    lines = [ln.split() for ln in text.split('\n')[1:]]
    parents = np.array([int(ln[0]) for ln in lines])
    leaf = np.array([int(ln[1]) for ln in lines])
    weights = np.array([float(ln[-1]) for ln in lines])
    assert (parents < np.arange(1, len(lines) + 1)).all()       # parents come first
    assert np.bincount(parents).max() <= 8                      # at most k children
    assert (weights[leaf == 0] == 0).all() and (weights[leaf == 1] >= 0).all()
    # IDF log(N / n_i) on the words, N = 12 images; a word in every image weighs 0
    assert (weights[leaf == 1] > 0).mean() > 0.5 and weights.max() <= np.log(12) + 1e-6
    assert leaf.sum() == info.words


def test_training_is_deterministic_end_to_end(small_vocabulary: Path, tmp_path: Path) -> None:
    again = voc.train(SMALL, tmp_path / 'again.txt').path  # renders, ORB, clustering, weights
    assert again.read_bytes() == small_vocabulary.read_bytes()


def test_tree_is_deterministic_and_a_trailing_newline_is_rejected(tmp_path: Path) -> None:
    desc = np.random.default_rng(0).integers(0, 256, (3000, 32), dtype=np.uint8)
    one = voc.build_tree(desc, 6, 3, seed=4)
    two = voc.build_tree(desc, 6, 3, seed=4)
    assert one.parents == two.parents
    assert all(np.array_equal(a, b) for a, b in zip(one.descriptors, two.descriptors))
    text = voc.vocabulary_text(one, voc.idf_weights(one, [desc[:1500], desc[1500:]], 6), 6, 3)
    bad = tmp_path / 'bad.txt'
    bad.write_text(text + '\n')
    with pytest.raises(voc.ParameterError, match='ends with a newline'):
        voc.read_vocabulary(bad)
    bad.write_bytes(b'\x00\x01binary')
    with pytest.raises(voc.ParameterError, match='not "k L scoring weighting"'):
        voc.read_header(bad)


def test_cache_key_follows_the_parameters() -> None:
    assert SMALL.cache_name() != voc.VocabularyParams().cache_name()
    assert SMALL.cache_name() == voc.VocabularyParams(**SMALL.__dict__).cache_name()
    assert voc.VocabularyParams().cache_name().startswith('orbvoc_k10_L5_seed1_')
    with pytest.raises(voc.ParameterError, match='k=30'):
        voc.VocabularyParams(k=30)


@needs_orbslam3
def test_orbslam3_loads_our_vocabulary(small_vocabulary: Path, tmp_path: Path) -> None:
    from vslam_weather_ros.slam.orbslam3_runner import Orbslam3Process

    log = tmp_path / 'orbslam3.log'
    with Orbslam3Process(small_vocabulary, StereoRig.paper(*SIZE), 30.0, log_path=log) as proc:
        assert proc.info['pid'] == proc.pid
        proc.finish()
        assert proc.close() == 0
    assert 'Vocabulary loaded' in log.read_text()


# --------------------------------------------------------------------------- conversions

def test_est_frame_left_optical_matches_the_rig(sequence: Path, tmp_path: Path,
                                                ros_env: dict[str, str]) -> None:
    """camera_info.csv (left camera, NED/FRD) -> optical T_c0_c -> evaluate: zero error."""
    seq = open_sequence(sequence)
    T_ned_opt = [Pose.from_matrix(_with_rotation(r.T_ned_camera.matrix(), R_FRD_OPTICAL))
                 .matrix() for r in seq.records]  # noqa: N806
    T_c0_c = np.linalg.inv(T_ned_opt[0]) @ np.stack(T_ned_opt)  # noqa: N806
    cam = Trajectory.from_matrices(seq.stamps_ns, T_c0_c)
    tum = write_tum(tmp_path / 'CameraTrajectory.txt', cam)
    gt = read_native_ground_truth(sequence)
    base = optical_to_base(cam, seq.rig)
    rel_gt = np.linalg.inv(gt.matrices()[0]) @ gt.matrices()
    assert np.allclose(base.matrices(), rel_gt, atol=1e-6)
    out = tmp_path / 'eval'
    res = subprocess.run([str(installed_executable('evaluate')), '--gt', str(sequence),
                          '--est', str(tum), '--est-frame', 'left_optical', '--out', str(out),
                          '--no-plots'], capture_output=True, text=True, env=ros_env,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['paper_mean_error_m'] < 1e-5
    # the same file read as base_link is far off: the flag is what makes it right
    res = subprocess.run([str(installed_executable('evaluate')), '--gt', str(sequence),
                          '--est', str(tum), '--out', str(tmp_path / 'raw'), '--no-plots'],
                         capture_output=True, text=True, env=ros_env, timeout=120)
    assert res.returncode == 0, res.stderr
    raw = json.loads((tmp_path / 'raw' / 'metrics.json').read_text())
    assert raw['paper_mean_error_m'] > 1.0


def _with_rotation(T: np.ndarray, R: np.ndarray) -> np.ndarray:  # noqa: N803
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ R
    return out


# --------------------------------------------------------------------------- ORB-SLAM3 runs

@needs_orbslam3
def test_offline_orbslam3_tracks_a_generated_sequence(small_vocabulary: Path, sequence: Path,
                                                      tmp_path: Path,
                                                      ros_env: dict[str, str]) -> None:
    cam_tum, stats = tmp_path / 'CameraTrajectory.txt', tmp_path / 'run.json'
    res = subprocess.run([str(installed_executable('orbslam3')), '--path', str(sequence),
                          '--vocabulary', str(small_vocabulary), '--camera-tum', str(cam_tum),
                          '--tum', str(tmp_path / 'base.txt'), '--json', str(stats)],
                         capture_output=True, text=True, env=ros_env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    run = json.loads(stats.read_text())
    print(res.stdout.strip())
    assert run['frames'] == FRAMES and run['crash'] == '' and run['final_trajectory']
    assert run['tracked'] >= FRAMES - 2 and run['new_maps'] == 0, run
    settle = run['trajectory_settle']  # read once still for 3 s, not at once
    assert settle['settled'] and 3.0 <= settle['waited_s'] < 60.0 and settle['reads'] >= 6
    out = tmp_path / 'eval'
    res = subprocess.run([str(installed_executable('evaluate')), '--gt', str(sequence),
                          '--est', str(cam_tum), '--est-frame', 'left_optical', '--out',
                          str(out), '--no-plots'], capture_output=True, text=True,
                         env=ros_env, timeout=120)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    print(f"ORB-SLAM3 {FRAMES} frames: paper metric {metrics['paper_mean_error_m']:.3f} m over "
          f"{metrics['path_length_m']:.1f} m, coverage {metrics['coverage']:.3f}")
    assert metrics['coverage'] >= 0.97
    # measured 0.02-0.05 m over ~16 m at 400x300; 1 % of the path is a clear failure line
    assert metrics['paper_mean_error_m'] < 0.01 * metrics['path_length_m'], metrics
    # the base_link TUM it wrote scores the same as the camera file converted by evaluate
    base = subprocess.run([str(installed_executable('evaluate')), '--gt', str(sequence),
                           '--est', str(tmp_path / 'base.txt'), '--out', str(tmp_path / 'e2'),
                           '--no-plots'], capture_output=True, text=True, env=ros_env,
                          timeout=120)
    assert base.returncode == 0, base.stderr
    other = json.loads((tmp_path / 'e2' / 'metrics.json').read_text())
    assert abs(other['paper_mean_error_m'] - metrics['paper_mean_error_m']) < 1e-6


class _FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


@pytest.mark.parametrize('changes_until_s, max_wait_s, settled, waited_s', [
    (0.0, 60.0, True, 3.0),     # still from the start: one still_s of reads
    (4.0, 60.0, True, 7.0),     # an adjustment lands at 4 s: 3 s of stillness after it
    (100.0, 10.0, False, 10.0),  # never still: the bound ends the wait
])
def test_the_final_trajectory_is_read_once_it_stops_changing(
        changes_until_s: float, max_wait_s: float, settled: bool, waited_s: float) -> None:
    from vslam_weather_ros.slam.orbslam3_child import read_settled

    clock = _FakeClock()

    def read() -> list:  # the poses change (a bundle adjustment) until changes_until_s
        return [(0.0, [min(clock.now, changes_until_s)])]

    points, settle = read_settled(read, still_s=3.0, max_wait_s=max_wait_s, poll_s=0.5,
                                  clock=clock, sleep=clock.sleep)
    assert (settle.settled, settle.waited_s) == (settled, pytest.approx(waited_s))
    assert points == [(0.0, [min(waited_s, changes_until_s)])]
    assert settle.reads == round(waited_s / 0.5) + 1


@needs_orbslam3
def test_orbslam3_runs_without_loop_closing(small_vocabulary: Path, sequence: Path) -> None:
    """``loopClosing: 0`` (the upstream SO3::exp aborts came from that thread): it tracks."""
    from vslam_weather_ros.slam.orbslam3_runner import run_sequence

    run, _ = run_sequence(sequence, small_vocabulary, max_frames=30, loop_closing=False)
    assert run.failure is None and run.tracked >= 28, run.summary()
    assert run.events.get('loops', 0) == 0


@needs_orbslam3
def test_a_new_map_is_dated_at_the_frame_that_made_it(small_vocabulary: Path,
                                                      sequence: Path) -> None:
    """Map events are judged by their frames (issue 9: merges onto far maps), so a line must
    be read at the frame that printed it: the first map at frame 0, the map ORB-SLAM3 makes
    after a loss at the frame where tracking starts over (black frames 0.2 s apart pass its
    5 s of RECENTLY_LOST in 16 frames; measured: ``NO_IMAGES_YET`` at that frame)."""
    from vslam_weather_ros.slam.orbslam3_log import MapEvent, NEW_MAP
    from vslam_weather_ros.slam.orbslam3_runner import Orbslam3Process, to_gray

    seq = open_sequence(sequence)
    black = np.zeros(SIZE[::-1], np.uint8)
    states: list[str] = []
    with Orbslam3Process(small_vocabulary, seq.rig, 30.0) as proc:
        for i in range(TRACKED_FIRST):
            left, right = seq.read_images(i)
            states.append(proc.track(i, int(seq.stamps_ns[i]), to_gray(left),
                                     to_gray(right)).state)
        for i in range(TRACKED_FIRST, TRACKED_FIRST + 40):
            stamp = int(seq.stamps_ns[TRACKED_FIRST - 1]) + (i - TRACKED_FIRST + 1) * 200_000_000
            states.append(proc.track(i, stamp, black, black).state)
        events = [e for e in proc.map_log.events if e.kind == NEW_MAP]
        proc.close()
    assert states[TRACKED_FIRST - 1] == 'OK' and states[TRACKED_FIRST] == 'RECENTLY_LOST', states
    restart = next(i for i in range(TRACKED_FIRST, len(states)) if states[i] != 'RECENTLY_LOST')
    assert events == [MapEvent(0, NEW_MAP, 0), MapEvent(restart, NEW_MAP, 1)], (events, states)


@needs_orbslam3
def test_the_sim3_guard_is_preloaded_unless_switched_off(small_vocabulary: Path,
                                                         sequence: Path) -> None:
    """Guarded where it can be built (it changes nothing but the abort: test_sim3_guard);
    the stats say which, so a row never claims a guard that did not run."""
    from vslam_weather_ros.slam.orbslam3_runner import run_sequence
    from vslam_weather_ros.slam.sim3_guard import build_guard

    buildable = build_guard().path is not None
    for wanted in (True, False):
        run, _ = run_sequence(sequence, small_vocabulary, max_frames=10, sim3_guard=wanted)
        assert run.failure is None, run.summary()
        stats = run.stats()
        assert stats['sim3_guard'] is (wanted and buildable) and stats['sim3_rescues'] == 0


LOOP_FREE_FRAMES = 300


@needs_orbslam3
def test_no_false_loop_closure_on_a_stretch_that_never_revisits_a_place(
        small_vocabulary: Path, tmp_path_factory: pytest.TempPathFactory,
        ros_env: dict[str, str]) -> None:
    """A loop closure on a route stretch that revisits no place is perceptual aliasing.

    Before the worlds were de-aliased (terrain ground texture every 22.5 m, road every 20 m),
    ORB-SLAM3 with this very vocabulary closed 1 and 2 false loops in two runs over these 300
    frames of terrain_dust_50 at 800x600 (urban_fog_100: 1 and 1); with the full k=10 L=5
    vocabulary 2-3 per run, each a pose jump of a texture period.  On today's worlds: 0 in
    every run (2 with this vocabulary, 2 with the full one; urban_fog_100 likewise).
    """
    from vslam_weather_ros.evaluation.trajectory import read_native_ground_truth
    from vslam_weather_ros.slam.orbslam3_runner import run_sequence

    root = tmp_path_factory.mktemp('loopfree')
    res = subprocess.run([str(installed_executable('generate')), '--seq', 'terrain_dust_50',
                          '--out', str(root), '--max-frames', str(LOOP_FREE_FRAMES),
                          '--no-progress'], capture_output=True, text=True, env=ros_env,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    path = root / 'terrain_dust_50'
    gt = read_native_ground_truth(path).positions_m
    apart = np.linalg.norm(gt[:, None, :2] - gt[None, :, :2], axis=-1)
    far_in_time = np.abs(np.subtract.outer(np.arange(len(gt)), np.arange(len(gt)))) > 90
    assert apart[far_in_time].min() > 10.0, 'the stretch must not revisit a place'
    run, _ = run_sequence(path, small_vocabulary)
    print(run.summary())
    assert run.failure is None and run.tracked >= LOOP_FREE_FRAMES - 2, run.summary()
    assert run.events.get('loops', 0) == 0 and run.events.get('new_maps', 0) == 0, run.summary()


@needs_orbslam3
def test_a_crash_in_the_child_is_a_tracking_failure(small_vocabulary: Path,
                                                    sequence: Path) -> None:
    import os

    from vslam_weather_ros.slam.orbslam3_runner import run_sequence

    def segfault_at_10(proc, reply) -> None:  # noqa: ANN001
        if reply.index == 10:
            os.kill(proc.pid, signal.SIGSEGV)

    run, rig = run_sequence(sequence, small_vocabulary, max_frames=30,
                            observer=segfault_at_10)
    assert run.failure is not None and run.failure.kind == 'crash (SIGSEGV)'
    assert run.failure.frame == 11 and run.states[-1] == 'CRASHED' and run.frames == 12
    stats = run.stats()
    assert stats['crash_frame'] == 11 and 'crash (SIGSEGV) at frame 11' in stats['crash']
    assert stats['untracked'] == 30 - run.tracked >= 19  # the frames never fed count too
    traj = run.trajectory(rig)  # the per-frame poses up to the crash are kept
    assert traj is not None and 8 <= len(traj) <= 11


def test_a_crash_is_told_by_the_line_that_says_why(tmp_path: Path) -> None:
    """The table's crash cell had held three lines of log: a tracking message, the signature."""
    from vslam_weather_ros.slam.orbslam3_runner import _failure_line

    log = tmp_path / 'orbslam3.log'
    log.write_text(
        'New Map created with 530 points\n'
        "Sophus ensure failed in function 'static Sophus::SO3<Scalar_> Sophus::SO3<Scalar_, "
        "Options>::expAndTheta(const Tangent&, Scalar*) [with Scalar_ = float]', file "
        "'/project/orbslam3/Thirdparty/Sophus/sophus/so3.hpp', line 614.\n"
        'SO3::exp failed! omega: -nan -nan -nan, real: -nan, img: -nan\n\n')
    assert _failure_line(log) == 'SO3::exp failed! omega: -nan -nan -nan, real: -nan, img: -nan'
    log.write_text('Frame 1\nNew Map created with 530 points\n')
    assert _failure_line(log) == 'New Map created with 530 points'  # nothing says why: the last
    log.write_text('x' * 500 + ' failed\n')
    assert len(_failure_line(log)) == 160 and _failure_line(log).endswith('...')
    assert _failure_line(tmp_path / 'missing.log') == ''


@needs_orbslam3
def test_a_crash_while_we_write_a_frame_is_reported_not_our_silent_death(
        small_vocabulary: Path, sequence: Path, tmp_path: Path,
        ros_env: dict[str, str]) -> None:
    """The CLIs run with SIGPIPE at its default; a frame written to a dead child must not kill us.

    Twice a whole sweep died without a word when ORB-SLAM3 aborted during its first frames:
    the next frame went into a closed socket.  Here the child is killed, reaped, and the next
    frame is written to it, in a process with the CLIs' SIGPIPE disposition.
    """
    script = tmp_path / 'crash_mid_write.py'
    script.write_text(textwrap.dedent(f"""
        import os, signal, sys, time
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # what cli_argv() does for the CLIs
        from vslam_weather_ros.slam.orbslam3_runner import run_sequence

        def kill_at_2(proc, reply):
            if reply.index == 2:
                os.kill(proc.pid, signal.SIGKILL)
                while open(f'/proc/{{proc.pid}}/stat').read().rsplit(')', 1)[1].split()[0] != 'Z':
                    time.sleep(0.01)  # dead (a zombie, its socket closed) before the next frame

        run, _ = run_sequence({str(sequence)!r}, {str(small_vocabulary)!r}, max_frames=12,
                              observer=kill_at_2)
        print('RESULT', run.failure.kind if run.failure else None, run.frames, flush=True)
    """))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env=ros_env, timeout=300)
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
    assert 'RESULT crash (SIGKILL)' in res.stdout, res.stdout + res.stderr[-2000:]


def _sweep_orbslam3(vocabulary: Path, sequence: Path, tmp_path: Path, env: dict[str, str],
                    *extra: str) -> tuple[Path, dict]:
    """``sweep --slam orbslam3`` over the test sequence; returns (report folder, its row)."""
    data = tmp_path / 'data'
    data.mkdir()
    (data / 'urban_default').symlink_to(sequence)
    out = tmp_path / 'sweep'
    res = subprocess.run([str(installed_executable('sweep')), '--seqs', 'urban_default',
                          '--slam', 'orbslam3', '--vocabulary', str(vocabulary), '--data-root',
                          str(data), '--out', str(out), '--no-progress', '--width',
                          str(SIZE[0]), '--height', str(SIZE[1]), *extra],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return out, json.loads((out / 'sweep.json').read_text())['rows'][0]


@needs_orbslam3
def test_sweep_reports_a_hang_as_a_row(small_vocabulary: Path, sequence: Path,
                                       tmp_path: Path, ros_env: dict[str, str]) -> None:
    out, row = _sweep_orbslam3(small_vocabulary, sequence, tmp_path, ros_env,
                               '--max-frames', '20', '--frame-timeout', '0.001',
                               '--no-loop-closing')
    assert row['status'] == 'lost' and 'hang at frame 0' in row['crash'], row
    md = (out / 'sweep.md').read_text()
    assert 'hang at frame 0' in md
    assert 'ORB-SLAM3 stereo, loop closing off, first 20 frames' in md  # a table says how


@needs_orbslam3
def test_sweep_scores_the_median_of_runs(small_vocabulary: Path, sequence: Path,
                                         tmp_path: Path, ros_env: dict[str, str]) -> None:
    out, row = _sweep_orbslam3(small_vocabulary, sequence, tmp_path, ros_env,
                               '--max-frames', '30', '--runs', '3', '--baseline')
    runs = [json.loads((out / 'urban_default' / f'run{k}' / 'orbslam3.json').read_text())
            for k in range(3)]
    assert all(r['frames'] == 30 and r['crash'] == '' for r in runs)
    # loops are dated and judged against the route in every run (none on 30 frames)
    assert all(r['loop_frames'] == [] and r['false_loop_frames'] == [] for r in runs), runs
    assert all(r['map_events'] == [[0, 'new_map', 0]] for r in runs), runs
    assert 'median of 3 runs' in row['note'] and row['crash'] == '', row
    assert row['status'] == 'ok' and row['paper_metric_m'] < 0.1, row
    assert row['ms_per_frame'] > 0 and row['loops'] == 0 and row['false_loops'] == 0
    assert row['loop_frames_per_run'] == [[], [], []] and row['false_loops_per_run'] == [0] * 3
    assert 0 < row['baseline_vo_m'] < 0.5  # the baseline VO beside it, same 30 frames
    assert '| baseline VO (m) |' in (out / 'sweep.md').read_text()


@needs_orbslam3
def test_resume_with_baseline_adds_the_vo_column_without_rerunning_orbslam3(
        small_vocabulary: Path, sequence: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Rows kept from a sweep without ``--baseline`` had an empty VO column (2026-12-18)."""
    out, row = _sweep_orbslam3(small_vocabulary, sequence, tmp_path, ros_env, '--max-frames',
                               '20')
    assert row['baseline_vo_m'] is None
    stats = out / 'urban_default' / 'orbslam3.json'
    kept = stats.stat().st_mtime_ns
    res = subprocess.run([str(installed_executable('sweep')), '--seqs', 'urban_default',
                          '--slam', 'orbslam3', '--vocabulary', str(small_vocabulary),
                          '--data-root', str(tmp_path / 'data'), '--out', str(out),
                          '--no-progress', '--width', str(SIZE[0]), '--height', str(SIZE[1]),
                          '--max-frames', '20', '--resume', '--baseline'],
                         capture_output=True, text=True, env=ros_env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    (again,) = json.loads((out / 'sweep.json').read_text())['rows']
    assert stats.stat().st_mtime_ns == kept  # ORB-SLAM3 was not run again
    assert again['paper_metric_m'] == row['paper_metric_m'] and 0 < again['baseline_vo_m'] < 0.5
    saved = json.loads((out / 'urban_default' / 'row.json').read_text())['row']
    assert saved['baseline_vo_m'] == again['baseline_vo_m']  # the next resume keeps it


# --------------------------------------------------------------------------- the node

def test_config_yaml_mirrors_the_node_defaults() -> None:
    from dataclasses import asdict

    import yaml

    from vslam_weather_ros.nodes.orbslam3 import Orbslam3NodeConfig

    path = Path(__file__).resolve().parent.parent / 'config' / 'orbslam3.yaml'
    params = yaml.safe_load(path.read_text())['orbslam3']['ros__parameters']
    assert params == asdict(Orbslam3NodeConfig())


@pytest.mark.dds
@needs_orbslam3
def test_node_publishes_odometry_over_dds(small_vocabulary: Path, sequence: Path,
                                          ros_env: dict[str, str]) -> None:
    import rclpy
    from nav_msgs.msg import Odometry

    from vslam_weather_ros.ros import qos

    rclpy.init()
    listener = rclpy.create_node('orbslam3_test_listener')
    got: list[Odometry] = []
    listener.create_subscription(Odometry, '/orbslam3/odom', got.append, qos.odometry_qos())
    player = None
    node = subprocess.Popen([str(installed_executable('orbslam3')), '--vocabulary',
                             str(small_vocabulary)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=ros_env)
    try:
        deadline = time.monotonic() + 60
        while listener.count_publishers('/orbslam3/odom') < 1:
            assert time.monotonic() < deadline and node.poll() is None, 'node did not start'
            rclpy.spin_once(listener, timeout_sec=0.1)
        player = subprocess.Popen([str(installed_executable('player')), '--path', str(sequence),
                                   '--rate', '0.5', '--wait-for-subscribers', '1'],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  env=ros_env)
        deadline = time.monotonic() + 120
        while player.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(listener, timeout_sec=0.1)
        # The node queues what ORB-SLAM3 has not tracked yet (its start-up alone took 13 s on
        # two loaded cores): wait while poses still come, not a fixed time.
        last, quiet_since, deadline = -1, time.monotonic(), time.monotonic() + 240
        while len(got) < FRAMES and time.monotonic() < deadline and \
                time.monotonic() - quiet_since < 20:
            rclpy.spin_once(listener, timeout_sec=0.1)
            if len(got) != last:
                last, quiet_since = len(got), time.monotonic()
        assert player.returncode == 0, player.communicate()[0]
    finally:
        if player is not None and player.poll() is None:
            player.kill()
            player.communicate(timeout=10)
        node.send_signal(signal.SIGINT)
        try:
            log, _ = node.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            node.kill()
            log, _ = node.communicate()
        listener.destroy_node()
        rclpy.try_shutdown()
    print(log[-1500:])
    assert 'orbslam3 done' in log and 'tracking state OK' in log, log[-3000:]
    # Every frame reached ORB-SLAM3 (none dropped while it was busy), and a pose for nearly all.
    assert f'orbslam3 done: {FRAMES} pairs tracked' in log, log[-3000:]
    assert ', 0 pairs dropped ' in log and ', 0 unpaired images dropped' in log, log[-3000:]
    assert ' the Sim3 abort guard' in log and ' degenerate Sim3 samples skipped' in log
    assert len(got) >= 0.9 * FRAMES, (len(got), log[-3000:])
    assert got[0].header.frame_id == 'map' and got[0].child_frame_id == 'base_link'
    xs = [m.pose.pose.position.x for m in got]
    assert xs[-1] > 5.0  # the car drives forward (+x of base_link at the start)


@pytest.mark.dds
@needs_orbslam3
def test_play_with_slam_runs_orbslam3_under_ros2_launch(
        small_vocabulary: Path, sequence: Path, tmp_path: Path) -> None:
    """The paper's SLAM through the real ``ros2 launch``: every pose ORB-SLAM3 published is in
    the bag, because the player stays until ``/orbslam3/odom`` is quiet (with a fixed 3 s the
    launch stopped it with 25 of 300 pairs queued, 2026-12-22)."""
    env = require_ros2_cli()
    params = tmp_path / 'orbslam3.yaml'
    params.write_text(f'orbslam3:\n  ros__parameters:\n    vocabulary: {small_vocabulary}\n')
    bag = tmp_path / 'run'
    done = subprocess.run(
        [*ros2_command(), 'launch', 'vslam_weather_ros', 'play_with_slam.launch.py',
         f'path:={sequence}', f'out:={bag}', 'rate:=0.5', 'slam_executable:=orbslam3',
         'slam_name:=orbslam3', 'slam_odom:=/orbslam3/odom', f'slam_params:={params}'],
        env=env, capture_output=True, text=True, timeout=300)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-3000:]
    assert 'Traceback' not in text and text.count('process has finished cleanly') == 3, \
        text[-3000:]
    assert 'settled: /orbslam3/odom quiet for 2 s' in text, text[-3000:]
    done_line = re.search(r'orbslam3 done: \d+ pairs tracked, (\d+) poses published', text)
    assert done_line is not None, text[-3000:]
    published = int(done_line.group(1))
    assert ', 0 left unprocessed at stop' in text, text[-3000:]
    per_topic = check_complete_bag(bag)
    assert per_topic['/ground_truth/odom'] == FRAMES, per_topic
    assert per_topic['/orbslam3/odom'] == published >= 0.9 * FRAMES, (per_topic, published)


class _Output:
    """A child's merged stdout/stderr, read on a thread (a full pipe must never stall it)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        import threading

        self.text = ''
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            self.text += line

    def join(self) -> str:
        self._thread.join(10)
        return self.text


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.dds
@needs_orbslam3
@pytest.mark.parametrize('how', [*SEQUENCES, 'sigkill'])
def test_node_stops_cleanly_and_orbslam3_is_reaped(
        how: str, small_vocabulary: Path, sequence: Path, ros_env: dict[str, str]) -> None:
    """Mid-stream stop of orbslam3 + a looping player in one process group, as under launch.

    The group's SIGINT also reaches ORB-SLAM3's child: it must not read as a tracking failure.
    SIGKILL of the node (no clean-up possible) must not leave ORB-SLAM3 running either.
    """
    procs = start_group([
        [str(installed_executable('orbslam3')), '--vocabulary', str(small_vocabulary)],
        [str(installed_executable('player')), '--path', str(sequence), '--loop',
         '--wait-for-subscribers', '1']],
        ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = _Output(procs[0])
    try:
        wait_for(lambda: 'tracking state' in out.text, 120.0, procs, 'ORB-SLAM3 never tracked')
        child = int(out.text.split('ORB-SLAM3 started (pid ')[1].split(')')[0])
        if how == 'sigkill':
            procs[0].kill()
        else:
            SEQUENCES[how](procs)
        codes = [p.wait(timeout=30) for p in procs[:1]]
        if how == 'sigkill':
            procs[1].send_signal(signal.SIGINT)
        procs[1].communicate(timeout=30)
    finally:
        kill_leftovers(procs)
    log = out.join()
    deadline = time.monotonic() + 5
    while not _gone(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(child), f'{how}: ORB-SLAM3 (pid {child}) was left running'
    if how == 'sigkill':
        return
    assert codes == [0], (codes, log[-3000:])
    assert 'Traceback' not in log and 'tracking failure' not in log, log[-3000:]
    done = [ln for ln in log.splitlines() if ln.startswith('orbslam3 done: ')]
    assert len(done) == 1 and ' pairs dropped ' in done[0], log[-3000:]


@pytest.mark.dds
@needs_orbslam3
def test_a_node_that_cannot_keep_up_drops_counted_and_logged(
        small_vocabulary: Path, sequence: Path, ros_env: dict[str, str]) -> None:
    """Player as fast as it can, a 2-pair queue: drops are logged and in the end line."""
    procs = start_group([
        [str(installed_executable('orbslam3')), '--vocabulary', str(small_vocabulary),
         '--ros-args', '-p', 'queue_size:=2'],
        [str(installed_executable('player')), '--path', str(sequence), '--rate', '0',
         '--wait-for-subscribers', '1']],
        ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = _Output(procs[0])
    try:
        assert procs[1].wait(timeout=120) == 0
        time.sleep(2.0)
        procs[0].send_signal(signal.SIGINT)
        assert procs[0].wait(timeout=30) == 0
    finally:
        kill_leftovers(procs)
    log = out.join()
    (done,) = [ln for ln in log.splitlines() if ln.startswith('orbslam3 done: ')]
    numbers = dict((what, int(n)) for n, what in re.findall(
        r'(\d+) (pairs tracked|pairs dropped|left unprocessed)', done))
    print(done)
    assert numbers['pairs dropped'] > 0, done
    assert sum(numbers.values()) <= FRAMES, done
    assert 'ORB-SLAM3 is behind: 2 pairs queued, dropped the oldest' in log, log[-3000:]


@pytest.mark.dds
@needs_orbslam3
def test_a_stop_while_the_node_trains_its_vocabulary_ends_it_at_once(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    """No cached vocabulary: the node trains one (30 s+); launch's SIGINT must not wait for it."""
    node = subprocess.Popen([str(installed_executable('orbslam3'))], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            env={**ros_env, 'XDG_CACHE_HOME': str(tmp_path)})
    time.sleep(4.0)  # rendering the training images
    assert node.poll() is None
    node.send_signal(signal.SIGINT)
    started = time.monotonic()
    try:
        log, _ = node.communicate(timeout=10)
    finally:
        if node.poll() is None:
            node.kill()
            node.communicate()
    assert node.returncode == 0 and time.monotonic() - started < 3.0, log[-2000:]
    assert 'stopped while building the vocabulary' in log and 'Traceback' not in log, log
    assert 'orbslam3 done: 0 pairs tracked' in log, log
    assert not list(tmp_path.rglob('*.txt')), 'a half-built vocabulary was left in the cache'


@pytest.mark.dds
@needs_orbslam3
def test_an_external_rclpy_shutdown_ends_the_node_cleanly(
        small_vocabulary: Path, ros_env: dict[str, str]) -> None:
    script = EXTERNAL_SHUTDOWN.format(module='orbslam3', delay=2.0)
    done = subprocess.run([sys.executable, '-c', script, '--vocabulary', str(small_vocabulary)],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'Traceback' not in done.stdout + done.stderr, done.stderr
    assert 'orbslam3 done: 0 pairs tracked' in done.stdout, done.stdout


def test_pair_queue_keeps_order_and_counts_what_it_drops() -> None:
    from vslam_weather_ros.ros.stereo_pairs import PairQueue, StereoPairer

    pairs = StereoPairer(max_pending=2)
    assert pairs.add('right', 2, 'r2') is None and pairs.add('left', 1, 'l1') is None
    assert pairs.add('left', 2, 'l2') == (2, 'l2', 'r2')
    assert pairs.add('right', 1, 'r1') is None and pairs.late == 1  # pair 1 after pair 2
    for stamp in (3, 4, 5):
        assert pairs.add('left', stamp, stamp) is None
    assert pairs.unpaired == 1  # l3 trimmed: 2 halves wait at most
    assert pairs.waiting == 2 and pairs.add('right', 5, 'r5') == (5, 5, 'r5')
    assert pairs.waiting == 1  # l4: never completed, counted as unpaired at the end
    queue: PairQueue[int] = PairQueue(3)
    assert [queue.put(i) for i in range(5)] == [None, None, None, 0, 1]
    assert queue.dropped == 2 and [queue.get(0) for _ in range(4)] == [2, 3, 4, None]


def test_the_core_never_imports_orbslam3(ros_env: dict[str, str]) -> None:
    """GPL-3 stays optional: importing our modules, adapters included, loads none of it."""
    code = ('import sys\n'
            'import vslam_weather_ros.cli.sweep, vslam_weather_ros.cli.evaluate\n'
            'import vslam_weather_ros.cli.vocabulary, vslam_weather_ros.slam.orbslam3_runner\n'
            'import vslam_weather_ros.slam.orbslam3_child, vslam_weather_ros.nodes.orbslam3\n'
            'print(sorted(m for m in sys.modules if m.startswith("orbslam3")))\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=ros_env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == '[]'


def test_report_gives_ratios_to_the_worlds_default_beside_the_papers() -> None:
    from vslam_weather_ros.evaluation.table import markdown_table, ratios_to_default, SweepRow

    rows = [SweepRow('urban_default', 0.5, coverage=1.0, frames=10, matched=10),
            SweepRow('urban_fog_100', 2.0, coverage=0.9, frames=10, matched=9,
                     slam_lost_frames=1, new_maps=1, loops=2, ms_per_frame=40.0),
            SweepRow('terrain_dust_75', None, frames=10, crash='ORB-SLAM3 crash (SIGSEGV)')]
    ratio = ratios_to_default(rows)
    assert ratio['urban_fog_100'] == (4.0, pytest.approx(3.76 / 1.71))
    assert ratio['terrain_dust_75'] == (None, None)  # no terrain_default; paper: lost
    md = markdown_table(rows)
    assert '| urban_fog_100 | 2.00 | 4.00 | 3.76 | 2.20 | 90.0 % | 1 | 1 | 2 |  | 40.0 |' in md
    assert '| terrain_dust_75 | lost |  | lost |  | 0.0 % | 10 |  |  | ORB-SLAM3 crash' in md
