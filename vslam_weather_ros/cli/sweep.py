"""``ros2 run vslam_weather_ros sweep --seqs urban_default,urban_fog_100 [--slam builtin|CMD]``.

For each sequence: generate it under the data root if it is missing, run a SLAM on it, score it
with the paper's metric (and the others), then write a Table-3-shaped report: ``sweep.md``,
``sweep.csv``, ``sweep.png`` (error per weather, urban and terrain side by side) plus one folder
per sequence with the estimate and its evaluation report.

``--slam builtin`` runs the baseline stereo VO offline (same code as the ``stereo_vo`` node, no
DDS: fast and deterministic).  ``--slam 'CMD ...'`` starts that command as the SLAM node, plays
the sequence to it over DDS with the ``player``, records its pose topic (``--slam-topic``,
Odometry or PoseStamped) with the ``recorder`` and scores the bag: any ROS 2 stereo SLAM that
reads ``/stereo/{left,right}/{image_raw,camera_info}`` plugs in this way (use ``--ros-args -r``
in CMD to remap its own topic names).

``--slam orbslam3`` runs the real ORB-SLAM3 (stereo; optional, GPL-3: ``./scripts/setup
--with-orbslam3``) offline over the frames, in a child process so that a crash or a hang is a
row (``crash`` column, with the frame) and never a lost sweep; the rows also carry ORB-SLAM3's
lost frames, new maps and ms/frame.  Its vocabulary is ``--vocabulary FILE`` or ours, built
once and cached (``vocabulary``).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
import json
import os
from pathlib import Path
import shlex
import shutil
import signal
import subprocess
import sys
import time
from typing import Iterator, Sequence

from vslam_weather_ros.catalog import expand_ids, SequenceSpec
from vslam_weather_ros.cli.common import cli_argv, print_error
from vslam_weather_ros.errors import (
    EvaluationError, ParameterError, SequenceError, VslamWeatherError)
from vslam_weather_ros.evaluation.metrics import evaluate, EvaluationConfig
from vslam_weather_ros.evaluation.pattern import other_runs_crashed
from vslam_weather_ros.evaluation.report import atomic_write_text, json_safe, write_report
from vslam_weather_ros.evaluation.revisits import false_loops, false_merges
from vslam_weather_ros.evaluation.row_store import (load_saved, save_row,
                                                    settings_changes)
from vslam_weather_ros.evaluation.table import (
    AS_TRACKED_NOTE, bar_chart, markdown_table, SweepRow, write_csv)
from vslam_weather_ros.evaluation.trajectory import (
    read_bag, read_native_ground_truth, Trajectory, write_tum)
from vslam_weather_ros.render_host import current_render_host, RenderHost
from vslam_weather_ros.sim.code_digest import weather_code_digest, world_code_digest
from vslam_weather_ros.slam.orbslam3_log import LOOP, MapEvent, MERGE

PROG = 'sweep'
REPORT_FILES = ('sweep.md', 'sweep.csv', 'sweep.png', 'sweep.json')
#: ORB-SLAM3 rows: the final trajectory is read once it has settled after the last frame
#: (``slam/orbslam3_child.read_settled``); rows without the key read it at once.
TRAJECTORY_READ = 'settled'


@dataclass(frozen=True)
class SweepOptions:
    """Everything a sweep needs; ``slam`` is ``'builtin'`` or a command line."""

    specs: tuple[SequenceSpec, ...]
    out: Path
    slam: str = 'builtin'
    slam_topic: str = '/vo/odom'
    slam_type: str = 'nav_msgs/msg/Odometry'
    max_frames: int | None = None
    data_root: str | None = None
    width: int = 800
    height: int = 600
    seed: int = 0
    rate: float = 1.0
    vo_params: str | None = None
    settle_s: float = 60.0
    settle_quiet_s: float = 2.0
    discovery_timeout_s: float = 30.0
    overwrite: bool = False
    progress: bool = True
    vocabulary: str | None = None
    frame_timeout_s: float = 60.0
    loop_closing: bool = True
    sim3_guard: bool = True
    runs: int = 1
    baseline: bool = False
    resume: bool = False
    discard_generated: bool = False
    retries: int = 0
    report_only: bool = False

    @property
    def row_settings(self) -> dict:
        """What makes two rows comparable (``--resume`` reuses a row only under these).

        ``world_code``: rows rendered or scored by other simulator code (another default
        vocabulary too) are rerun, so a resumed sweep never mixes two worlds.  The weather's
        own physics is per row (:meth:`settings_for`).  ``sim3_guard`` (ORB-SLAM3 rows only):
        whether the child ran with the Sim3 abort guard (:mod:`~vslam_weather_ros.slam.
        sim3_guard`); see :func:`kept_row` for the rows made without it.
        ``trajectory_read``: when the final trajectory was taken (:data:`TRAJECTORY_READ`).
        """
        settings = {'slam': self.slam, 'runs': self.runs, 'max_frames': self.max_frames,
                    'width': self.width, 'height': self.height, 'seed': self.seed,
                    'vocabulary': self.vocabulary, 'vo_params': self.vo_params,
                    'rate': self.rate, 'loop_closing': self.loop_closing,
                    'retries': self.retries, 'world_code': world_code_digest()}
        if self.slam == 'orbslam3':
            settings['sim3_guard'] = self.sim3_guard
            settings['trajectory_read'] = TRAJECTORY_READ
        return settings

    def settings_for(self, spec: SequenceSpec) -> dict:
        """:attr:`row_settings` plus ``weather_code``, the physics of ``spec``'s weather.

        So a recalibrated fog level reruns the fog rows only, not the whole catalog
        (``sim/code_digest.py``).
        """
        return {**self.row_settings, 'weather_code': weather_code_digest(spec.weather)}


# --------------------------------------------------------------------------- sequences

def ensure_sequence(spec: SequenceSpec, options: SweepOptions) -> tuple[Path, bool]:
    """The sequence's native folder under the data root and whether this call generated it.

    A missing sequence is generated first; only those may be discarded afterwards
    (``--discard-generated``), a sequence that was already on disk is the user's data.
    """
    from vslam_weather_ros.paths import data_root, locate

    root = data_root(options.data_root)
    located = locate(spec.id, root)
    if located is not None:
        if located.kind != 'native':
            raise SequenceError(
                f'{located.path}: the sweep needs a native sequence folder; convert the bag '
                f'with `ros2 run vslam_weather_ros export` or remove it to regenerate')
        return located.path, False
    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.generate import GenerationOptions, generate_sequence

    gen = GenerationOptions(seed=options.seed, rig=StereoRig.paper(options.width, options.height),
                            max_frames=options.max_frames)
    return generate_sequence(spec, root, gen, progress=options.progress).path, True


def discard_if_generated(path: Path, generated: bool, options: SweepOptions) -> None:
    """``--discard-generated``: remove a sequence this sweep generated, once its row is saved.

    A whole route at 800x600 is ~1.9 GB of PNGs (urban), so the whole catalog would need
    ~70 GB of disk for data the report no longer reads; the row and the estimates stay.
    """
    if options.discard_generated and generated:
        shutil.rmtree(path)
        print(f'{PROG}: removed {path} (generated by this sweep, --discard-generated)',
              file=sys.stderr, flush=True)


def _add_baseline(row: SweepRow, spec: SequenceSpec, seq_dir: Path,
                  options: SweepOptions) -> SweepRow:
    """A kept row from a sweep without ``--baseline`` gets the VO column, not a SLAM rerun.

    The baseline VO is deterministic and takes seconds, where three ORB-SLAM3 runs take
    minutes; the row is saved again with it.
    """
    path, generated = ensure_sequence(spec, options)
    row = replace(row, baseline_vo_m=baseline_error(path, ground_truth(path, options.max_frames),
                                                    options))
    save_row(seq_dir, row, options.settings_for(spec))
    discard_if_generated(path, generated, options)
    return row


def reuse_notes(path: Path, frames: int, options: SweepOptions,
                spec: SequenceSpec) -> list[str]:
    """How a sequence found on disk differs from what this sweep would generate.

    Existing sequences are reused, never regenerated (never overwritten), so a shorter one,
    one at another resolution (which changes VO accuracy several-fold), one rendered by
    other simulator code or weather physics, or on another render host (other bits:
    :mod:`~vslam_weather_ros.render_host`) would otherwise make rows silently incomparable.
    Each difference is a warning on stderr and a row note.
    """
    from vslam_weather_ros.formats.native import open_sequence

    notes = []
    if options.max_frames is not None and frames < options.max_frames:
        notes.append(f'only {frames} of {options.max_frames} frames present')
    seq = open_sequence(path)
    rig = seq.rig
    if (rig.width, rig.height) != (options.width, options.height):
        notes.append(f'images {rig.width}x{rig.height}, not the {options.width}x'
                     f'{options.height} asked for')
    rendered_by, ours = (seq.meta.world_code if seq.meta else ''), world_code_digest()
    if rendered_by and rendered_by != ours:
        notes.append(f'rendered by other simulator code (world code {rendered_by}, this '
                     f'install {ours})')
    rendered_weather = seq.meta.weather_code if seq.meta else ''
    if rendered_weather and rendered_weather != (wanted := weather_code_digest(spec.weather)):
        notes.append(f'rendered with other weather physics (weather code {rendered_weather}, '
                     f'this install {wanted} for {spec.weather.to_string()})')
    if seq.meta and seq.meta.render_host:  # same code, other host: other bits (render_host)
        other = current_render_host().differences(RenderHost.from_mapping(seq.meta.render_host))
        if other:
            notes.append(f'rendered on another host (here vs there: {"; ".join(other)})')
    for note in notes:
        print(f'{PROG}: warning: {path}: {note}; scoring it as it is (remove it to '
              f'regenerate)', file=sys.stderr, flush=True)
    return notes


def ground_truth(path: Path, max_frames: int | None) -> Trajectory:
    gt = read_native_ground_truth(path)
    if max_frames is not None and len(gt) > max_frames:
        gt = gt.subset(range(max_frames))
    return gt


# --------------------------------------------------------------------------- SLAM runners

def run_builtin(path: Path, options: SweepOptions) -> tuple[Trajectory | None, dict]:
    from vslam_weather_ros.vo.stereo_vo import config_from_yaml, run_sequence, StereoVoConfig

    config = config_from_yaml(options.vo_params) if options.vo_params else StereoVoConfig()
    run = run_sequence(str(path), config, max_frames=options.max_frames)
    traj = run.trajectory()
    return (traj if len(traj) else None), run.stats


def run_orbslam3(path: Path, work_dir: Path, vocabulary: Path,
                 options: SweepOptions) -> tuple[Trajectory | None, dict]:
    """ORB-SLAM3 offline in a child process; its crash is in the stats, never raised.

    Beside the final trajectory (scored in the row) the per-frame poses as tracked go to
    ``estimate_online.txt`` with their paper metric in ``orbslam3.json``: a large final error
    with a small online one is a (false) loop closure, not drift.  The stats name the frames
    of the loops no revisit explains and of the merges into a map with no place in common
    (``false_loop_frames``, :mod:`~vslam_weather_ros.evaluation.revisits`).
    """
    from vslam_weather_ros.slam.orbslam3_runner import ChildFailure, run_sequence, TRACKED

    try:
        run, rig = run_sequence(path, vocabulary, max_frames=options.max_frames,
                                log_path=work_dir / 'orbslam3.log',
                                frame_timeout_s=options.frame_timeout_s,
                                loop_closing=options.loop_closing,
                                sim3_guard=options.sim3_guard)
    except ChildFailure as failure:  # did not even start: still a row, never a lost sweep
        stats = {'frames': 0, 'tracked': 0, 'untracked': options.max_frames or 0,
                 'crash': f'{failure} (at start-up)', 'crash_frame': None}
        atomic_write_text(work_dir / 'orbslam3.json', json.dumps(stats, indent=2) + '\n')
        return None, stats
    stats = run.stats()
    gt = ground_truth(path, options.max_frames)
    tracked = [state == TRACKED for state in run.states]
    stats['false_loop_frames'] = sorted(
        false_loops(gt.positions_m, run.event_frames(LOOP))
        + false_merges(gt.positions_m, tracked, run.map_events))
    online = run.trajectory(rig, online=True)
    if online is not None:
        write_tum(work_dir / 'estimate_online.txt', online)
        try:
            stats['online_paper_metric_m'] = evaluate(gt, online,
                                                      EvaluationConfig()).paper_error_m
        except EvaluationError:
            pass
    atomic_write_text(work_dir / 'orbslam3.json', json.dumps(json_safe(stats), indent=2) + '\n')
    return run.trajectory(rig), stats


def baseline_error(path: Path, gt: Trajectory, options: SweepOptions) -> float | None:
    """The baseline VO's paper metric on the same frames (``--baseline``), None if lost."""
    est, _ = run_builtin(path, options)
    if est is None:
        return None
    try:
        return evaluate(gt, est, EvaluationConfig()).paper_error_m
    except EvaluationError:
        return None


def run_orbslam3_median(path: Path, seq_dir: Path, vocabulary: Path, options: SweepOptions,
                        gt: Trajectory) -> tuple[Trajectory | None, dict]:
    """``options.runs`` ORB-SLAM3 runs (it is not deterministic: threads); the median one.

    Each run has its own folder ``run<k>/`` when there are several; the row is the median run
    (:func:`median_of_attempts`), its stats gain ``runs`` (every run's metric, None = lost),
    ``crashes`` (how many runs died) and ``median_run``.  ``--retries N`` starts up to N more
    runs while fewer than ``runs`` have finished: on whole routes with loop closing on the
    upstream ``SO3::exp`` abort killed two of three urban_default runs (2026-12-20), and the
    median of one finished and two partial runs is a partial row.
    """
    if options.runs == 1 and options.retries == 0:
        return run_orbslam3(path, seq_dir, vocabulary, options)
    remove_earlier_runs(seq_dir)
    outcomes = []
    finished = 0
    while finished < options.runs and len(outcomes) < options.runs + options.retries:
        work = seq_dir / f'run{len(outcomes)}'
        work.mkdir(parents=True, exist_ok=True)
        est, stats = run_orbslam3(path, work, vocabulary, options)
        try:
            metric = evaluate(gt, est, EvaluationConfig()).paper_error_m if est else None
        except EvaluationError:
            metric = None
        outcomes.append((metric, est, stats))
        finished += not stats.get('crash')

    metrics = [o[0] for o in outcomes]
    crashed = [bool(o[2].get('crash')) for o in outcomes]
    median = median_of_attempts(metrics, crashed, [int(o[2].get('tracked') or 0)
                                                   for o in outcomes], options.runs)
    metric, est, stats = outcomes[median]
    stats = dict(stats, runs=metrics, crashes=sum(crashed), median_run=median,
                 runs_wanted=options.runs,
                 loop_frames_per_run=[sorted(o[2].get('loop_frames', []) +
                                             o[2].get('merge_frames', [])) for o in outcomes],
                 false_loops_per_run=[len(o[2].get('false_loop_frames', [])) for o in outcomes])
    return est, stats


def remove_earlier_runs(seq_dir: Path) -> None:
    """Remove the ``run<k>/`` folders a row being rerun left, before its first attempt.

    They belong to the row this one replaces (or to attempts a kill cut short): a rerun with
    fewer attempts would leave them beside its own, and a reader of the folder would mix the
    two (urban_dust_50, 2026-12-21: run0-run5 of the 400 m sweep under the 600 m row).
    """
    for old in sorted(seq_dir.glob('run[0-9]*')):
        if old.is_dir() and old.name[3:].isdigit():
            shutil.rmtree(old)


def median_of_attempts(metrics: Sequence[float | None], crashed: Sequence[bool],
                       tracked: Sequence[int], runs: int) -> int:
    """Index of the row's run among all attempts (retries included).

    When ``runs`` attempts finished the median is taken over those alone: a retry replaces
    a crashed run, it does not add a vote.  Otherwise over every attempt by
    :func:`median_run`, so the row says how often it crashed rather than hiding it.
    """
    finished = [i for i, died in enumerate(crashed) if not died]
    pool = finished if len(finished) >= runs else list(range(len(metrics)))
    pick = median_run([metrics[i] for i in pool], [crashed[i] for i in pool],
                      [tracked[i] for i in pool])
    return pool[pick]


def median_run(metrics: Sequence[float | None], crashed: Sequence[bool],
               tracked: Sequence[int] | None = None) -> int:
    """Index of the median run: ranked by (unscorable, crashed, frames tracked, metric).

    A crashed run's metric covers only the frames before the crash, so it is not comparable
    with a run that went to the end: it ranks after every finished run.  (By metric alone the
    2026-12-15 sweep made the crashed run of ``urban_snow_50``, 0.28 m over 731 of 900 frames,
    the row, beside two finished runs of 0.26 and 0.28 m, and the row counted as untracked.)
    Among crashed runs the one that got further (``tracked`` frames) ranks first, for the
    same reason: a small metric over the first 222 frames is not a better run than one that
    crashed at frame 681 (urban_snow, 2026-12-18).
    """
    got = tracked if tracked is not None else [0] * len(metrics)
    order = sorted(range(len(metrics)),
                   key=lambda i: (metrics[i] is None, crashed[i],
                                  -got[i] if crashed[i] else 0, metrics[i] or 0.0))
    return order[(len(order) - 1) // 2]


def _orbslam3_row_fields(stats: dict) -> tuple[str, dict]:
    """(note, SweepRow fields) from :meth:`Orbslam3Run.stats`."""
    crash = stats.get('crash', '')
    if stats.get('crashes') and not crash:
        crash = other_runs_crashed(stats['crashes'], len(stats['runs']))
    parts = [f'{stats["lost"]} frames lost'] if stats.get('lost') else []
    if stats.get('never_initialised'):
        parts.append(f'never initialised ({stats.get("frames", 0)} frames)')
    if stats.get('new_maps'):
        parts.append(f'{stats["new_maps"]} new maps')
    if stats.get('loops'):
        parts.append(f'{stats["loops"]} loop/merge detections' + _loop_detail(stats))
    if stats.get('sim3_rescues'):
        parts.append(f'{stats["sim3_rescues"]} degenerate Sim3 samples skipped (each an abort '
                     f'without the guard)')
    if stats.get('runs'):
        runs = ' / '.join('lost' if m is None else f'{m:.2f}' for m in stats['runs'])
        wanted = stats.get('runs_wanted', len(stats['runs']))
        retried = len(stats['runs']) - wanted
        parts.append(f'median of {wanted} runs ({runs} m; row = run {stats["median_run"]}), '
                     f'{stats["crashes"]} crashed'
                     + (f', {retried} retried' if retried > 0 else ''))
    if stats.get('online_paper_metric_m') is not None:
        parts.append(AS_TRACKED_NOTE.format(stats['online_paper_metric_m']))
    fields = {'slam_lost_frames': stats.get('untracked', 0), 'new_maps': stats.get('new_maps', 0),
              'loops': stats.get('loops', 0), 'crash': crash,
              'ms_per_frame': stats.get('ms_per_frame'),
              'online_paper_metric_m': stats.get('online_paper_metric_m')}
    if 'false_loop_frames' in stats:  # runs before 2026-12-21 did not date their loops
        fields['false_loops'] = len(stats['false_loop_frames'])
    for name in ('loop_frames_per_run', 'false_loops_per_run'):
        if name in stats:
            fields[name] = stats[name]
    return '; '.join(parts), fields


def _loop_detail(stats: dict) -> str:
    """``: loops at frames 2790; merges at frames 2861 (into map 1) (false: 2861, ...)``.

    Runs made before loops and merges were told apart (no ``map_events``) dated both in
    ``loop_frames``: `` at frames ...``.
    """
    loops, false = stats.get('loop_frames') or [], stats.get('false_loop_frames')
    if 'map_events' in stats:
        merges = [f'{e.frame}' + (f' (into map {e.map_id})' if e.map_id is not None else '')
                  for e in map(MapEvent.from_list, stats['map_events']) if e.kind == MERGE]
        parts = ([f'loops at frames {", ".join(map(str, loops))}'] if loops else []) + \
            ([f'merges at frames {", ".join(merges)}'] if merges else [])
        text = ': ' + '; '.join(parts) if parts else ''
    else:
        text = f' at frames {", ".join(map(str, loops))}' if loops else ''
    if text and false:
        text += f' (false: {", ".join(map(str, false))}, no place seen before near)'
    return text


def _executable(name: str) -> str:
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError

    try:
        prefix = Path(get_package_prefix('vslam_weather_ros'))
    except PackageNotFoundError as err:
        raise ParameterError('vslam_weather_ros is not in the ament index: source '
                             'install/setup.bash (or scripts/env.sh) first') from err
    return str(prefix / 'lib' / 'vslam_weather_ros' / name)


def _stop(proc: subprocess.Popen, timeout_s: float) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait_for_line(log: Path, text: str, procs: Sequence[subprocess.Popen],
                   timeout_s: float) -> None:
    """Block until ``text`` appears in ``log`` (the recorder has subscribed), or fail.

    The recorder subscribes only once it sees the SLAM's publisher; playing before that would
    lose the first poses (they would count as a tracking gap that is not the SLAM's fault).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.is_file() and text in log.read_text(errors='replace'):
            return
        for proc in procs:
            if proc.poll() is not None:
                raise ParameterError(f'{proc.args[0]} exited with code {proc.returncode} '
                                     f'before playback (see {log.parent})')
        time.sleep(0.1)
    raise ParameterError(f'no publisher on the SLAM topic after {timeout_s:g} s ({text!r} '
                         f'not in {log}); check --slam-topic/--slam-type')


def run_external(path: Path, work_dir: Path, options: SweepOptions,
                 rate_hz: float) -> tuple[Trajectory | None, dict]:
    """Play ``path`` to the SLAM command over DDS and record its pose topic into a bag."""
    try:
        cmd = shlex.split(options.slam)
    except ValueError as err:
        raise ParameterError(f'--slam {options.slam!r}: {err}') from err
    bag = work_dir / 'estimate_bag'
    logs = {name: (work_dir / f'{name}.log').open('w') for name in ('slam', 'recorder')}
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    procs: list[subprocess.Popen] = []
    try:
        recorder = subprocess.Popen(
            [_executable('recorder'), '--out', str(bag), '--format', 'mcap', '--topics',
             f'{options.slam_topic}:{options.slam_type}'], stdout=logs['recorder'],
            stderr=subprocess.STDOUT, env=env)
        procs.append(recorder)
        try:
            slam = subprocess.Popen(cmd, stdout=logs['slam'], stderr=subprocess.STDOUT, env=env)
        except OSError as err:
            raise ParameterError(f'--slam {options.slam!r}: cannot start: {err}') from err
        procs.append(slam)
        _wait_for_line(work_dir / 'recorder.log', f'subscribed {options.slam_topic}',
                       [recorder, slam], timeout_s=options.discovery_timeout_s)
        player_cmd = [_executable('player'), '--path', str(path), '--rate', str(options.rate),
                      '--wait-for-subscribers', '1']
        if options.max_frames is not None:
            player_cmd += ['--duration', f'{(options.max_frames - 0.5) / rate_hz:.6f}']
        # The player stays until the SLAM has worked off its queue (its output is quiet).
        player_cmd += ['--settle-topic', options.slam_topic, '--settle-quiet',
                       f'{options.settle_quiet_s:g}', '--settle-timeout', f'{options.settle_s:g}']
        player = subprocess.run(player_cmd, capture_output=True, text=True, env=env)
        if player.returncode != 0:
            raise SequenceError(f'player failed on {path}: '
                                f'{(player.stderr or player.stdout).strip().splitlines()[-1:]}')
        if slam.poll() is not None:
            note = f'SLAM command exited early with code {slam.returncode}'
        else:
            note = ''
        _stop(slam, 20.0)
        _stop(recorder, 30.0)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for log in logs.values():
            log.close()
    try:
        traj = read_bag(bag, options.slam_topic)
    except EvaluationError as err:
        return None, {'note': f'{note} no poses recorded: {err}'.strip()}
    return traj, {'note': note} if note else {}


# --------------------------------------------------------------------------- the sweep

@dataclass(frozen=True)
class SweepResult:
    rows: tuple[SweepRow, ...]
    files: dict[str, Path]


def _row(spec: SequenceSpec, gt: Trajectory, est: Trajectory | None, seq_dir: Path,
         note: str) -> SweepRow:
    if est is None:
        return SweepRow(spec.id, None, frames=len(gt), note=note or 'no pose at all')
    write_tum(seq_dir / 'estimate.txt', est)
    try:
        res = evaluate(gt, est, EvaluationConfig())
    except EvaluationError as err:
        return SweepRow(spec.id, None, frames=len(gt), note=str(err))
    write_report(seq_dir, res, title=spec.id, extra={'sequence_id': spec.id, 'note': note})
    return SweepRow(spec.id, res.paper_error_m, res.final_error_m, res.drift_m_per_100m,
                    res.ate_m.rmse, res.coverage, res.gt_frames, res.matched, res.path_length_m,
                    note)


def _same_unless_crashed(options: SweepOptions, spec: SequenceSpec) -> Iterator[dict]:
    """Settings whose rows equal ours as long as none of their runs crashed.

    Fewer ``--retries``: retries start only after a crash.  No Sim3 guard (rows from before
    the guard have no ``sim3_guard`` key): the guard acts only where an unguarded run aborts.
    """
    guards: tuple[bool | None, ...] = (options.sim3_guard,)
    if options.slam == 'orbslam3' and options.sim3_guard:
        guards += (False, None)  # None: the key is missing
    for retries in range(options.retries + 1):
        for guard in guards:
            if (retries, guard) == (options.retries, options.sim3_guard):
                continue
            settings = replace(options, retries=retries).settings_for(spec)
            if guard is None:
                settings.pop('sim3_guard', None)
            elif 'sim3_guard' in settings:
                settings['sim3_guard'] = guard
            yield settings


def with_available_guard(options: SweepOptions) -> SweepOptions:
    """``options`` with ``sim3_guard`` off where it cannot be built: rows say what ran."""
    if not options.sim3_guard:
        return options
    from vslam_weather_ros.slam.sim3_guard import build_guard

    build = build_guard()
    if build.path is not None:
        return options
    print(f'{PROG}: ORB-SLAM3 runs without the Sim3 abort guard: {build.reason}',
          file=sys.stderr)
    return replace(options, sim3_guard=False)


def kept_row(seq_dir: Path, spec: SequenceSpec, options: SweepOptions) -> SweepRow | None:
    """The finished row ``--resume`` keeps, or None to run the sequence.

    A row saved under :func:`_same_unless_crashed` settings whose runs all finished is what
    this sweep would have produced too, so it is kept: resuming a sweep with ``--retries 3``,
    or with the Sim3 guard, reruns only the rows where a run crashed.
    """
    saved = load_saved(seq_dir)  # read once, compared with every acceptable settings
    if saved is None:
        return None
    row, made_under = saved
    if made_under == json_safe(options.settings_for(spec)):
        return row
    if any(made_under == json_safe(s) for s in _same_unless_crashed(options, spec)):
        return None if row.crash else row
    return None


def run_sweep(options: SweepOptions) -> SweepResult:
    out = options.out
    existing = [out / name for name in REPORT_FILES if (out / name).exists()]
    if existing and not (options.overwrite or options.resume or options.report_only):
        raise EvaluationError(f'{existing[0]} exists; choose another --out, pass --overwrite, '
                              'or --resume to keep the finished sequences')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise EvaluationError(f'--out {out}: cannot create the report folder: '
                              f'{err.strerror or err}') from err
    from tqdm import tqdm

    vocabulary = None
    if options.report_only:
        return write_sweep_report(reported_rows(options), options)
    if options.slam == 'orbslam3':
        from vslam_weather_ros.slam.orbslam3_runner import orbslam3_available
        from vslam_weather_ros.slam.vocabulary import resolve_vocabulary

        why = orbslam3_available()
        if why:
            raise ParameterError(f'--slam orbslam3: {why}')
        vocabulary = resolve_vocabulary(
            options.vocabulary, progress=lambda m: print(f'{PROG}: {m}', file=sys.stderr))
        options = with_available_guard(options)
    rows: list[SweepRow] = []
    bar = tqdm(options.specs, desc='sweep', unit='seq', disable=not options.progress)
    for spec in bar:
        bar.set_postfix_str(spec.id)
        done = kept_row(out / spec.id, spec, options) if options.resume else None
        if done is not None:
            if options.baseline and options.slam != 'builtin' and done.baseline_vo_m is None:
                done = _add_baseline(done, spec, out / spec.id, options)
            rows.append(done)
            continue
        path, generated = ensure_sequence(spec, options)
        gt = ground_truth(path, options.max_frames)
        short = '; '.join(reuse_notes(path, len(gt), options, spec))
        seq_dir = out / spec.id
        seq_dir.mkdir(parents=True, exist_ok=True)
        extra: dict = {}
        if options.slam == 'builtin':
            est, stats = run_builtin(path, options)
            note = f'{stats.get("lost", 0)} frames lost' if stats.get('lost') else ''
        elif options.slam == 'orbslam3':
            assert vocabulary is not None
            est, stats = run_orbslam3_median(path, seq_dir, vocabulary, options, gt)
            note, extra = _orbslam3_row_fields(stats)
        else:
            from vslam_weather_ros.formats.native import open_sequence

            rate_hz = open_sequence(path).meta.rate_hz if (path / 'sequence.yaml').exists() \
                else 30.0
            est, stats = run_external(path, seq_dir, options, rate_hz)
            note = stats.get('note', '')
        if options.baseline and options.slam != 'builtin':
            extra['baseline_vo_m'] = baseline_error(path, gt, options)
        rows.append(replace(_row(spec, gt, est, seq_dir,
                                 '; '.join(n for n in (short, note) if n)), **extra))
        save_row(seq_dir, rows[-1], options.settings_for(spec))
        discard_if_generated(path, generated, options)
        if options.progress:
            r = rows[-1]
            tqdm.write(f'{spec.id}: {r.cell()} m (coverage {100 * r.coverage:.0f} %, '
                       f'{r.path_m:.1f} m)')
    return write_sweep_report(rows, options)


def reported_rows(options: SweepOptions) -> list[SweepRow]:
    """``--report-only``: the saved rows of ``options.specs``, running nothing.

    A row ``--resume`` would keep is reported as it is; one made under other settings is
    reported with a note naming what differs (``stale: sim3_guard unset -> True``), so a
    table of rows from several sittings can be read before the stale ones are rerun.  An id
    without a row is left out and said on stderr.
    """
    rows: list[SweepRow] = []
    for spec in options.specs:
        seq_dir = options.out / spec.id
        done = kept_row(seq_dir, spec, options)
        if done is None and (saved := load_saved(seq_dir)) is not None:
            stale = 'stale: ' + ', '.join(settings_changes(saved[1], options.settings_for(spec)))
            done = replace(saved[0], note='; '.join(n for n in (saved[0].note, stale) if n))
        if done is None:
            print(f'{PROG}: {spec.id}: no row in {seq_dir} (left out of the report)',
                  file=sys.stderr)
            continue
        rows.append(done)
    return rows


def write_sweep_report(rows: list[SweepRow], options: SweepOptions) -> SweepResult:
    """The sweep's report files from its rows: markdown, CSV, chart and JSON."""
    out = options.out
    slam_name = {'builtin': 'baseline stereo VO', 'orbslam3': 'ORB-SLAM3 stereo'}.get(
        options.slam, options.slam)
    loops_off = options.slam == 'orbslam3' and not options.loop_closing
    title = (f'Weather sweep, {slam_name}' + (', loop closing off' if loops_off else '')
             + (f', first {options.max_frames} frames' if options.max_frames else ''))
    files = {
        'markdown': out / 'sweep.md', 'csv': out / 'sweep.csv', 'chart': out / 'sweep.png',
        'json': out / 'sweep.json'}
    atomic_write_text(files['markdown'], markdown_table(rows, title=title))
    write_csv(files['csv'], rows)
    bar_chart(files['chart'], rows, title=title)
    summary = {'title': title, 'slam': options.slam, 'max_frames': options.max_frames,
               'loop_closing': not loops_off,
               # every row field: the pattern check reads the runs' loops and the error as
               # tracked from here
               'rows': [{**asdict(r), 'status': r.status} for r in rows]}
    atomic_write_text(files['json'], json.dumps(json_safe(summary), indent=2, allow_nan=False)
                      + '\n')
    return SweepResult(tuple(rows), files)


# --------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Run a SLAM over several weather sequences and write a '
        'Table-3-shaped report (Markdown, CSV, bar chart).')
    p.add_argument('--seqs', required=True, metavar='ID[,ID...]',
                   help='comma-separated catalog ids, or all / urban / terrain')
    p.add_argument('--slam', default='builtin', metavar='builtin|orbslam3|CMD',
                   help='builtin = baseline VO offline; orbslam3 = ORB-SLAM3 offline in a '
                   'child process (optional, GPL-3); else a command that starts a ROS 2 '
                   'SLAM node (played to over DDS)')
    p.add_argument('--vocabulary', default=None, metavar='FILE',
                   help='ORB-SLAM3 vocabulary (ORBvoc.txt); default: ours, built and cached')
    p.add_argument('--frame-timeout', type=float, default=60.0, metavar='S',
                   help='--slam orbslam3: a frame unanswered this long is a hang')
    p.add_argument('--no-loop-closing', dest='loop_closing', action='store_false',
                   help='--slam orbslam3: switch its loop closing off (loopClosing: 0): no '
                   'false loops and none of the upstream SO3::exp aborts, but no loop check')
    p.add_argument('--no-sim3-guard', dest='sim3_guard', action='store_false',
                   help='--slam orbslam3: run it without the guard that skips the degenerate '
                   'Sim3 samples upstream aborts on (SO3::exp failed, ORB_SLAM3 #608)')
    p.add_argument('--runs', type=int, default=1, metavar='N',
                   help='--slam orbslam3: runs per sequence, the row is the median one '
                   '(ORB-SLAM3 is not deterministic; the issue asks for 3)')
    p.add_argument('--retries', type=int, default=0, metavar='N',
                   help='--slam orbslam3: start up to N more runs while fewer than --runs '
                   'have finished without a crash; the median is over the finished ones')
    p.add_argument('--baseline', action='store_true',
                   help='also run the baseline VO on each sequence and report its error '
                   "beside the SLAM's")
    p.add_argument('--slam-topic', default='/vo/odom', help='pose topic of the SLAM command')
    p.add_argument('--slam-type', default='nav_msgs/msg/Odometry',
                   choices=('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped'),
                   help='message type of --slam-topic')
    p.add_argument('--max-frames', type=int, default=None, metavar='N',
                   help='use (and generate) only the first N frames of each sequence')
    p.add_argument('--out', type=Path, default=Path('sweep'), help='report folder')
    p.add_argument('--data-root', default=None, help='where sequences are found/generated')
    p.add_argument('--width', type=int, default=800, help='image width when generating')
    p.add_argument('--height', type=int, default=600, help='image height when generating')
    p.add_argument('--seed', type=int, default=0, help='world seed when generating')
    p.add_argument('--rate', type=float, default=1.0,
                   help='playback rate for a SLAM command (lower it if it cannot keep up)')
    p.add_argument('--vo-params', default=None, metavar='YAML',
                   help='stereo_vo.yaml-style parameters for the builtin VO')
    p.add_argument('--overwrite', action='store_true', help='replace an existing report')
    p.add_argument('--report-only', action='store_true',
                   help='write the report from the rows saved under --out and run nothing; '
                   'rows made under other settings are listed with what differs')
    p.add_argument('--resume', action='store_true',
                   help='keep the sequences already finished in --out under the same settings '
                   '(their row.json) and run only the rest; the report is rewritten')
    p.add_argument('--discard-generated', action='store_true',
                   help='remove each sequence this sweep generates once its row is saved '
                   '(whole routes are ~2 GB each); sequences already on disk are kept')
    p.add_argument('--no-progress', action='store_true', help='no progress bars')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(cli_argv(argv))
    if args.max_frames is not None and args.max_frames < 3:
        parser.error(f'--max-frames {args.max_frames}: need at least 3 frames to score')
    if args.runs < 1:
        parser.error(f'--runs {args.runs}: must be >= 1')
    if args.retries < 0:
        parser.error(f'--retries {args.retries}: must be >= 0')
    if args.rate <= 0:
        parser.error(f'--rate {args.rate}: must be > 0 for a SLAM command')
    if args.slam.strip() == '':
        parser.error('--slam: give builtin or a command')
    try:
        options = SweepOptions(
            specs=tuple(expand_ids(args.seqs)), out=args.out, slam=args.slam.strip(),
            slam_topic=args.slam_topic, slam_type=args.slam_type, max_frames=args.max_frames,
            data_root=args.data_root, width=args.width, height=args.height, seed=args.seed,
            rate=args.rate, vo_params=args.vo_params, overwrite=args.overwrite,
            progress=not args.no_progress, vocabulary=args.vocabulary,
            frame_timeout_s=args.frame_timeout, runs=args.runs, baseline=args.baseline,
            resume=args.resume, loop_closing=args.loop_closing, sim3_guard=args.sim3_guard,
            report_only=args.report_only,
            discard_generated=args.discard_generated, retries=args.retries)
        result = run_sweep(options)
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    print(result.files['markdown'].read_text(), flush=True)
    for kind, path in result.files.items():
        print(f'wrote {kind}: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
