"""A short weather sweep end to end: generate (real MuJoCo) -> VO -> evaluate -> Table 3 report.

One sweep over three ids (urban clear and heavy fog, terrain clear) with the builtin VO, then
the same data through an external SLAM command (our ``stereo_vo`` node over DDS), and the bad
inputs.  Sequences are tiny (30 frames at 320x240) to keep this under a minute on two cores.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, replace
import json
from pathlib import Path
import shutil
import subprocess
from test.helpers import installed_executable

import pytest

from vslam_weather_ros.catalog import parse_sequence_id, SequenceSpec
from vslam_weather_ros.cli import sweep
from vslam_weather_ros.evaluation.pattern import as_tracked_m, check_pattern
from vslam_weather_ros.evaluation.row_store import load_row
from vslam_weather_ros.evaluation.table import (bar_text, markdown_table, PAPER_TABLE3,
                                                SweepRow, tracking_table)
from vslam_weather_ros.render_host import current_render_host
from vslam_weather_ros.sim.code_digest import weather_code_digest, world_code_digest

pytestmark = pytest.mark.slow

IDS = ('urban_default', 'urban_fog_100', 'terrain_default')
SMALL = ['--max-frames', '30', '--width', '320', '--height', '240', '--no-progress']


@pytest.fixture(scope='module')
def builtin_sweep(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('sweep')
    data, out = root / 'data', root / 'report'
    code = sweep.main(['--seqs', ','.join(IDS), '--data-root', str(data), '--out', str(out),
                       *SMALL])
    assert code == 0
    return {'data': data, 'out': out}


def test_generates_missing_sequences_and_writes_the_report(builtin_sweep: dict) -> None:
    data, out = builtin_sweep['data'], builtin_sweep['out']
    for seq_id in IDS:
        assert (data / seq_id / 'airsim_rec.txt').is_file()
        metrics = json.loads((out / seq_id / 'metrics.json').read_text())
        assert metrics['gt_frames'] == 30
        assert (out / seq_id / 'estimate.txt').is_file()
    rows = list(csv.DictReader((out / 'sweep.csv').open()))
    assert [r['sequence_id'] for r in rows] == ['urban_default', 'terrain_default',
                                                'urban_fog_100']
    by_id = {r['sequence_id']: r for r in rows}
    assert by_id['urban_default']['status'] == 'ok'
    assert float(by_id['urban_default']['paper_metric_m']) < 0.05 * float(
        by_id['urban_default']['path_m'])
    assert float(by_id['urban_fog_100']['paper_orbslam3_m']) == PAPER_TABLE3['urban_fog_100']
    md = (out / 'sweep.md').read_text()
    assert '| weather (levels) | urban | terrain |' in md
    assert '| default |' in md and '| fog (100 %) |' in md
    assert (out / 'sweep.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert json.loads((out / 'sweep.json').read_text())['slam'] == 'builtin'


def test_reuses_sequences_and_refuses_to_overwrite_a_report(builtin_sweep: dict,
                                                            tmp_path: Path) -> None:
    data, out = builtin_sweep['data'], builtin_sweep['out']
    stamp = (data / 'urban_default' / 'airsim_rec.txt').stat().st_mtime_ns
    before = (out / 'sweep.md').read_text()
    res = subprocess.run([str(installed_executable('sweep')), '--seqs', 'urban_default',
                          '--data-root', str(data), '--out', str(out), *SMALL],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and 'sweep.md exists' in res.stderr, res.stderr
    assert (out / 'sweep.md').read_text() == before
    again = tmp_path / 'again'
    assert sweep.main(['--seqs', 'urban_default', '--data-root', str(data), '--out', str(again),
                       *SMALL]) == 0
    assert (data / 'urban_default' / 'airsim_rec.txt').stat().st_mtime_ns == stamp
    first = json.loads((out / 'urban_default' / 'metrics.json').read_text())
    second = json.loads((again / 'urban_default' / 'metrics.json').read_text())
    assert first['paper_mean_error_m'] == second['paper_mean_error_m']  # deterministic


def test_resume_keeps_finished_sequences_and_reruns_under_other_settings(
        builtin_sweep: dict, tmp_path: Path) -> None:
    """A sweep stopped part-way picks up where it was; a row from other settings is rerun."""
    data, out = builtin_sweep['data'], builtin_sweep['out']
    part = tmp_path / 'part'
    shutil.copytree(out / 'urban_default', part / 'urban_default')  # as if killed after it
    kept = (part / 'urban_default' / 'estimate.txt').stat().st_mtime_ns
    assert json.loads((part / 'urban_default' / 'row.json').read_text())['row'][
        'sequence_id'] == 'urban_default'
    assert sweep.main(['--seqs', 'urban_default,terrain_default', '--data-root', str(data),
                       '--out', str(part), '--resume', *SMALL]) == 0
    assert (part / 'urban_default' / 'estimate.txt').stat().st_mtime_ns == kept  # not rerun
    assert (part / 'terrain_default' / 'estimate.txt').is_file()
    ours = {r['sequence_id']: r for r in csv.DictReader((part / 'sweep.csv').open())}
    full = {r['sequence_id']: r for r in csv.DictReader((out / 'sweep.csv').open())}
    assert ours['urban_default'] == full['urban_default']  # the same row, read back exactly
    # Another frame count makes the kept row incomparable: it is run again.
    assert sweep.main(['--seqs', 'urban_default', '--data-root', str(data), '--out',
                       str(part), '--resume', *SMALL[:1], '20', *SMALL[2:]]) == 0
    assert (part / 'urban_default' / 'estimate.txt').stat().st_mtime_ns != kept
    assert json.loads((part / 'urban_default' / 'row.json').read_text())['settings'][
        'max_frames'] == 20


def test_discard_generated_removes_only_what_the_sweep_generated(
        builtin_sweep: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The disk a whole-catalog sweep needs is one sequence, never the user's data."""
    data, out = tmp_path / 'data', tmp_path / 'out'
    shutil.copytree(builtin_sweep['data'] / 'urban_default', data / 'urban_default')
    assert sweep.main(['--seqs', 'urban_default,terrain_default', '--data-root', str(data),
                       '--out', str(out), '--discard-generated', *SMALL]) == 0
    assert (data / 'urban_default' / 'airsim_rec.txt').is_file()  # was there: kept
    assert not (data / 'terrain_default').exists()  # generated here: gone once scored
    assert f'removed {data / "terrain_default"}' in capsys.readouterr().err
    rows = {r['sequence_id']: r for r in csv.DictReader((out / 'sweep.csv').open())}
    full = {r['sequence_id']: r for r in csv.DictReader(
        (builtin_sweep['out'] / 'sweep.csv').open())}
    assert rows['terrain_default'] == full['terrain_default']
    assert (out / 'terrain_default' / 'estimate.txt').is_file()
    # A resumed sweep reads the kept row: it needs no sequence and regenerates none.
    assert sweep.main(['--seqs', 'terrain_default', '--data-root', str(data), '--out',
                       str(out), '--resume', '--discard-generated', *SMALL]) == 0
    assert not (data / 'terrain_default').exists()


def test_shorter_existing_sequence_is_reported_not_silent(
        builtin_sweep: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A reused 30-frame 320x240 sequence for --max-frames 40 at 800x600 says so."""
    out = tmp_path / 'longer'
    args = ['--seqs', 'urban_default', '--data-root', str(builtin_sweep['data']), '--out',
            str(out), '--max-frames', '40', '--no-progress']
    assert sweep.main(args) == 0
    err = capsys.readouterr().err
    assert 'only 30 of 40 frames present' in err and 'images 320x240, not the 800x600' in err
    (row,) = list(csv.DictReader((out / 'sweep.csv').open()))
    assert row['note'] == ('only 30 of 40 frames present; images 320x240, not the 800x600 '
                           'asked for') and row['frames'] == '30'
    # the same size as asked: no note
    assert sweep.main([*args[:-3], '--max-frames', '30', '--width', '320', '--height', '240',
                       '--out', str(tmp_path / 'same'), '--no-progress']) == 0
    assert 'warning' not in capsys.readouterr().err


def test_unusable_out_folder_is_one_line(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    code = sweep.main(['--seqs', 'urban_default', '--data-root', str(tmp_path / 'd'),
                       '--out', str(blocker / 'report'), '--no-progress'])
    err = capsys.readouterr().err
    assert code == 1 and err.count('\n') == 1, err
    assert f'--out {blocker / "report"}: cannot create the report folder' in err
    assert not (tmp_path / 'd').exists()


@pytest.mark.dds
def test_external_slam_command_over_dds(builtin_sweep: dict, tmp_path: Path,
                                        ros_env: dict[str, str]) -> None:
    """Any SLAM command plugs in; here our own node, played to over DDS and recorded."""
    out = tmp_path / 'ext'
    cmd = [str(installed_executable('sweep')), '--seqs', 'urban_default', '--data-root',
           str(builtin_sweep['data']), '--out', str(out), '--slam',
           str(installed_executable('stereo_vo')), '--rate', '0.5', *SMALL]
    res = subprocess.run(cmd, capture_output=True, text=True, env=ros_env, timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    (row,) = list(csv.DictReader((out / 'sweep.csv').open()))
    assert float(row['coverage']) >= 0.9, row
    assert (out / 'urban_default' / 'estimate_bag' / 'metadata.yaml').is_file()
    offline = json.loads((builtin_sweep['out'] / 'urban_default' / 'metrics.json').read_text())
    # Same VO code, same frames: over DDS it scores like offline (up to the frames it got).
    assert float(row['paper_metric_m']) < 2 * offline['paper_mean_error_m'] + 0.05


def test_table_cells_mark_lost_and_partial() -> None:
    rows = [SweepRow('urban_fog_25', 1.234, coverage=1.0, frames=10, matched=10),
            SweepRow('urban_fog_50', 2.5, coverage=0.8, frames=10, matched=8),
            SweepRow('urban_fog_75', None, frames=10, note='no pose at all'),
            SweepRow('terrain_fog_75', 9.0, coverage=1.0)]
    md = markdown_table(rows)
    assert '| fog (25/50/75 %) | 1.23 / 2.50* / lost | 9.00 | 2.05 / 1.70 / 1.54 | 106.38 |' in md


def test_bad_arguments(tmp_path: Path) -> None:
    exe = str(installed_executable('sweep'))
    cases = [(['--seqs', 'urban_fog_30'], 1, "'urban_fog_30' is not in the catalog"),
             (['--seqs', 'urban_default', '--max-frames', '2'], 2, '--max-frames'),
             (['--seqs', 'urban_default', '--slam', ''], 2, '--slam'),
             (['--seqs', 'urban_default', '--retries', '-1'], 2, '--retries -1'),
             ([], 2, '--seqs')]
    for args, code, message in cases:
        res = subprocess.run([exe, *args, '--out', str(tmp_path / 'r'), '--data-root',
                              str(tmp_path / 'd')], capture_output=True, text=True, timeout=60)
        assert res.returncode == code, (args, res.stderr)
        assert message in res.stderr, (args, res.stderr)
    assert not (tmp_path / 'd').exists()


def test_row_settings_hold_loop_closing_and_the_world_code(tmp_path: Path) -> None:
    """A resumed row must come from the same simulator code: the default vocabulary and
    every sequence generated on the way follow it (2026-12-18: rows from before and after the
    road-snow change would have been joined)."""
    base = dict(specs=(), out=str(tmp_path), slam='orbslam3')
    spec = parse_sequence_id('urban_fog_50')
    settings = sweep.SweepOptions(**base).settings_for(spec)
    assert settings['loop_closing'] is True and settings['world_code'] == world_code_digest()
    assert settings['weather_code'] == weather_code_digest(spec.weather)
    assert sweep.SweepOptions(**base, loop_closing=False).row_settings['loop_closing'] is False


def test_a_sequence_from_other_simulator_code_is_reported_not_silent(
        builtin_sweep: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / 'data'
    shutil.copytree(builtin_sweep['data'] / 'urban_default', data / 'urban_default')
    meta = data / 'urban_default' / 'sequence.yaml'
    text = meta.read_text()
    assert f'world_code: {world_code_digest()}' in text  # generate stamps what rendered it
    clear = weather_code_digest(parse_sequence_id('urban_default').weather)
    assert f'weather_code: {clear}' in text
    host = current_render_host()
    assert f'gl_renderer: {host.gl_renderer}' in text  # and where it was rendered
    meta.write_text(text.replace(world_code_digest(), '0123456789abcdef')
                    .replace(clear, 'fedcba9876543210')
                    .replace(f'cpu_flags: {host.cpu_flags}', 'cpu_flags: 0badf1a90000'))
    assert sweep.main(['--seqs', 'urban_default', '--data-root', str(data), '--out',
                       str(tmp_path / 'report'), *SMALL]) == 0
    err = capsys.readouterr().err
    assert 'rendered by other simulator code (world code 0123456789abcdef, this install ' \
        f'{world_code_digest()})' in err, err
    assert 'rendered with other weather physics (weather code fedcba9876543210, this ' \
        f'install {clear} for clear)' in err, err
    assert 'rendered on another host (here vs there: cpu_flags: ' \
        f'{host.cpu_flags} vs 0badf1a90000)' in err, err
    (row,) = list(csv.DictReader((tmp_path / 'report' / 'sweep.csv').open()))
    assert row['note'].startswith('rendered by other simulator code'), row


def test_the_median_run_ranks_crashed_runs_after_finished_ones() -> None:
    """A crashed run's metric covers only the frames before the crash: never the median of
    runs that finished (urban_snow_50, 2026-12-15: 0.26 / 0.28 finished, 0.28 crashed)."""
    assert sweep.median_run([0.26, 0.28, 0.28], [False, True, False]) == 2
    assert sweep.median_run([0.26, 0.28, 0.28], [False, False, True]) == 1
    assert sweep.median_run([0.5, 0.1, 0.3], [False, False, False]) == 2  # plain median
    assert sweep.median_run([0.22, 0.03, 0.06], [True, True, True]) == 2  # all crashed
    assert sweep.median_run([None, 0.4, 0.9], [False, True, False]) == 1  # lost ranks last
    assert sweep.median_run([0.1, 0.2], [True, False]) == 1  # even count: the better middle
    # Among crashed runs, the one that tracked longer first (urban_snow, 2026-12-18: crashed at
    # frames 681 and 222 beside one finished run; the 222-frame run was the row).
    assert sweep.median_run([0.29, 0.06, 0.43], [True, True, False], [681, 222, 900]) == 0
    assert sweep.median_run([0.29, 0.06, 0.43], [True, True, False]) == 1  # no counts: metric


def test_retries_replace_crashed_runs_and_the_median_is_over_finished_ones() -> None:
    """urban_default, whole route, 2026-12-20: two of three runs hit the upstream SO3::exp
    abort, and the median of one finished and two partial runs was a partial row."""
    assert sweep.median_of_attempts([0.70, 0.43, 0.52, 0.61, 0.55],
                                    [True, True, False, False, False], [2301, 1446, 2802,
                                                                        2802, 2802], 3) == 4
    # Too few finished: the median over every attempt, crashes ranked after finished runs.
    assert sweep.median_of_attempts([0.70, 0.43, 0.52, 0.2], [True, True, False, True],
                                    [2301, 1446, 2802, 100], 3) == 0
    assert sweep.median_of_attempts([0.5, 0.1, 0.3], [False] * 3, [9] * 3, 3) == 2


def test_retries_start_runs_only_while_too_few_have_finished(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The loop around the child runs; the child itself is tested with ORB-SLAM3 in
    test_orbslam3.py (a real SIGSEGV is a crash row)."""
    results = iter([({'crash': 'crash (SIGABRT) at frame 5', 'tracked': 5}),
                    ({'crash': '', 'tracked': 9}), ({'crash': '', 'tracked': 9}),
                    ({'crash': 'crash (SIGSEGV) at frame 2', 'tracked': 2}),
                    ({'crash': '', 'tracked': 9})])
    started = []

    def one_run(path, work_dir, vocabulary, options):  # noqa: ANN001, ANN202
        started.append(work_dir.name)
        return None, next(results)

    monkeypatch.setattr(sweep, 'run_orbslam3', one_run)
    for earlier in ('run0', 'run7', 'runs_note'):  # a replaced row's attempts; not an attempt
        (tmp_path / earlier).mkdir()
        (tmp_path / earlier / 'orbslam3.log').write_text('from the row this one replaces')
    options = sweep.SweepOptions(specs=(), out=tmp_path, slam='orbslam3', runs=3, retries=5)
    _, stats = sweep.run_orbslam3_median(tmp_path, tmp_path, tmp_path, options, None)
    assert started == ['run0', 'run1', 'run2', 'run3', 'run4']  # stopped at 3 finished
    assert not (tmp_path / 'run7').exists() and not (tmp_path / 'run0' / 'orbslam3.log').exists()
    assert (tmp_path / 'runs_note' / 'orbslam3.log').exists()
    assert stats['crashes'] == 2 and stats['runs_wanted'] == 3 and stats['median_run'] in (1, 2, 4)
    note, fields = sweep._orbslam3_row_fields(dict(stats, lost=0))
    assert 'median of 3 runs (lost / lost / lost / lost / lost m' in note, note
    assert '2 crashed, 2 retried' in note and fields['crash'] == '2 of 5 runs crashed'

    started.clear()
    results = iter([{'crash': 'crash (SIGABRT) at frame 5', 'tracked': 5}] * 2)
    options = replace(options, runs=1, retries=1)
    _, stats = sweep.run_orbslam3_median(tmp_path, tmp_path, tmp_path, options, None)
    assert started == ['run0', 'run1'] and stats['crashes'] == 2  # runs + retries at most


def test_resume_with_retries_reruns_only_rows_where_a_run_crashed(tmp_path: Path) -> None:
    from vslam_weather_ros.evaluation.row_store import save_row

    plain = sweep.SweepOptions(specs=(), out=tmp_path, slam='orbslam3', runs=3)
    fine, crashed = parse_sequence_id('urban_default'), parse_sequence_id('urban_snow')
    for spec, crash in ((fine, ''), (crashed, '2 of 3 runs crashed')):
        (tmp_path / spec.id).mkdir()
        save_row(tmp_path / spec.id, SweepRow(spec.id, 0.5, frames=9, crash=crash),
                 plain.settings_for(spec))
    retrying = replace(plain, retries=3)

    def kept(spec: SequenceSpec, options: sweep.SweepOptions) -> SweepRow | None:
        return sweep.kept_row(tmp_path / spec.id, spec, options)

    assert kept(fine, retrying) == kept(fine, plain) is not None
    assert kept(crashed, plain) is not None and kept(crashed, retrying) is None
    assert kept(fine, replace(retrying, runs=5)) is None  # other settings still rerun


def test_the_row_note_tells_loops_from_merges_and_names_the_false_ones() -> None:
    stats = {'lost': 1160, 'new_maps': 9, 'loops': 2, 'loop_frames': [2790],
             'merge_frames': [2861], 'false_loop_frames': [2861],
             'map_events': [[0, 'new_map', 0], [2508, 'new_map', 8], [2790, 'loop', None],
                            [2861, 'merge', 1]]}
    note, fields = sweep._orbslam3_row_fields(stats)
    assert ('2 loop/merge detections: loops at frames 2790; merges at frames 2861 (into map 1)'
            ' (false: 2861, no place seen before near)') in note, note
    assert fields['loops'] == 2 and fields['false_loops'] == 1
    # a run from before merges were told apart dated both as loops
    old = {'lost': 0, 'loops': 2, 'loop_frames': [1290, 2790], 'false_loop_frames': [1290]}
    assert '2 loop/merge detections at frames 1290, 2790 (false: 1290,' in \
        sweep._orbslam3_row_fields(old)[0]


def test_the_error_as_tracked_is_a_row_field_and_in_the_note() -> None:
    note, fields = sweep._orbslam3_row_fields({'lost': 0, 'online_paper_metric_m': 0.7812})
    assert fields['online_paper_metric_m'] == 0.7812
    assert 'online (as tracked) 0.78 m' in note
    row = SweepRow('urban_default', 0.5, note=note)
    assert as_tracked_m(dict(asdict(row), online_paper_metric_m=None)) == 0.78  # older rows


def test_every_runs_loops_are_row_fields_and_in_the_table() -> None:
    """``loops``/``false_loops`` are the median run's; the other runs' must not be lost."""
    stats = {'lost': 0, 'loops': 0, 'false_loop_frames': [],
             'loop_frames_per_run': [[], [2801], [1210, 2776]],
             'false_loops_per_run': [0, 0, 1]}
    _, fields = sweep._orbslam3_row_fields(stats)
    assert fields['loop_frames_per_run'] == [[], [2801], [1210, 2776]]
    assert fields['false_loops_per_run'] == [0, 0, 1]
    row = SweepRow('urban_default', 0.5, coverage=1.0, **fields)
    assert '| 0; runs 0 / 1 / 2 (1 false) |' in '\n'.join(tracking_table([row]))


def test_rows_saved_before_a_new_row_field_still_load(tmp_path: Path) -> None:
    """A row field added later (``false_loops``) must not make every saved row a rerun."""
    from vslam_weather_ros.evaluation.row_store import load_saved, save_row

    path = save_row(tmp_path, SweepRow('urban_default', 0.5, frames=9, loops=1), {'runs': 3})
    payload = json.loads(path.read_text())
    del payload['row']['false_loops']  # as written before the field existed
    path.write_text(json.dumps(payload))
    row, settings = load_saved(tmp_path)
    assert row.loops == 1 and row.false_loops is None and settings == {'runs': 3}
    payload['row']['no_such_field'] = 1  # a row from other code: not ours to guess
    path.write_text(json.dumps(payload))
    assert load_saved(tmp_path) is None
    del payload['row']['no_such_field'], payload['row']['paper_metric_m']  # required field
    path.write_text(json.dumps(payload))
    assert load_saved(tmp_path) is None


def test_resume_with_the_sim3_guard_reruns_only_rows_where_a_run_crashed(
        tmp_path: Path) -> None:
    """The guard acts only where an unguarded run aborts: a row from before it (no
    ``sim3_guard`` key) or from a run without it is kept when all its runs finished, and
    a guarded row is not what --no-sim3-guard asks for."""
    from vslam_weather_ros.evaluation.row_store import save_row

    guarded = sweep.SweepOptions(specs=(), out=tmp_path, slam='orbslam3', runs=3, retries=3)
    assert guarded.row_settings['sim3_guard'] is True
    assert 'sim3_guard' not in replace(guarded, slam='builtin').row_settings
    unguarded = replace(guarded, sim3_guard=False)
    rows = {}
    for name, crash, legacy in (('urban_default', '', True), ('urban_snow', '1 of 4 runs '
                                'crashed', True), ('urban_rain', '', False),
                                ('urban_fog_50', '2 of 5 runs crashed', False)):
        spec = parse_sequence_id(name)
        settings = unguarded.settings_for(spec)
        if legacy:
            del settings['sim3_guard']
        (tmp_path / name).mkdir()
        save_row(tmp_path / name, SweepRow(name, 0.5, frames=9, crash=crash), settings)
        rows[name] = spec

    def kept(name: str, options: sweep.SweepOptions) -> bool:
        return sweep.kept_row(tmp_path / name, rows[name], options) is not None

    assert [kept(n, guarded) for n in rows] == [True, False, True, False]
    assert [kept(n, unguarded) for n in rows] == [False, False, True, True]
    (tmp_path / 'terrain_default').mkdir()
    spec = rows['terrain_default'] = parse_sequence_id('terrain_default')
    save_row(tmp_path / spec.id, SweepRow(spec.id, 2.0, frames=9), guarded.settings_for(spec))
    assert kept(spec.id, guarded) and not kept(spec.id, unguarded)


def test_report_only_writes_the_saved_rows_and_names_what_made_one_stale(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A table of rows from several sittings, read before the stale ones are rerun (the
    whole-route rows before and after the Sim3 guard, 2026-12-21): nothing is generated."""
    from vslam_weather_ros.evaluation.row_store import save_row

    options = sweep.SweepOptions(specs=tuple(parse_sequence_id(i) for i in (
        'urban_default', 'urban_rain_100', 'urban_fog_50')), out=tmp_path, slam='orbslam3',
        runs=3, retries=3, data_root=str(tmp_path / 'no-data'), report_only=True)
    current, old = options.specs[0], options.specs[1]
    for spec, settings, crash in ((current, options.settings_for(current), ''),
                                  (old, replace(options, sim3_guard=False).settings_for(old),
                                   'ORB-SLAM3 crash (SIGABRT) at frame 645')):
        (tmp_path / spec.id).mkdir()
        save_row(tmp_path / spec.id, SweepRow(spec.id, 0.5, frames=9, note='n', crash=crash),
                 settings)
    result = sweep.run_sweep(options)
    assert [r.sequence_id for r in result.rows] == ['urban_default', 'urban_rain_100']
    assert result.rows[0].note == 'n'
    assert result.rows[1].note == 'n; stale: sim3_guard False -> True', result.rows[1].note
    assert 'urban_fog_50: no row' in capsys.readouterr().err
    assert not (tmp_path / 'no-data').exists()
    summary = json.loads(result.files['json'].read_text())
    assert [r['sequence_id'] for r in summary['rows']] == ['urban_default', 'urban_rain_100']


def test_sweep_without_a_compiler_records_an_unguarded_row(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
        ) -> None:
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'cache'))
    monkeypatch.setenv('CC', str(tmp_path / 'no-such-cc'))
    options = sweep.SweepOptions(specs=(), out=tmp_path, slam='orbslam3')
    assert sweep.with_available_guard(options).sim3_guard is False
    assert 'without the Sim3 abort guard' in capsys.readouterr().err
    assert sweep.with_available_guard(replace(options, sim3_guard=False)).sim3_guard is False


def test_resume_reruns_a_row_whose_weather_physics_changed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Recalibrating fog 50 % (2026-12-21) must rerun the fog-50 rows and keep the others:
    a whole-route ORB-SLAM3 row is ~20 min, the catalog ~12 h."""
    from vslam_weather_ros.evaluation.row_store import save_row
    from vslam_weather_ros.sim import weather_model

    options = sweep.SweepOptions(specs=(), out=tmp_path, slam='orbslam3', runs=3)
    specs = [parse_sequence_id(i) for i in ('terrain_default', 'terrain_fog_50')]
    for spec in specs:
        (tmp_path / spec.id).mkdir()
        save_row(tmp_path / spec.id, SweepRow(spec.id, 1.0, frames=9), options.settings_for(spec))
    assert all(sweep.kept_row(tmp_path / s.id, s, options) is not None for s in specs)
    retuned = tuple((level, 2 * v if level == 0.5 else v)
                    for level, v in weather_model.FOG_VISIBILITY_M)
    monkeypatch.setattr(weather_model, 'FOG_VISIBILITY_M', retuned)
    clear, fog = specs
    assert sweep.kept_row(tmp_path / clear.id, clear, options) is not None
    assert sweep.kept_row(tmp_path / fog.id, fog, options) is None


PUBLISHED_ROWS = Path(__file__).resolve().parents[1] / 'docs' / 'results'


def test_published_rows_stay_resumable() -> None:
    """The whole-route rows in docs/results are hours of ORB-SLAM3 runs, kept so that ``sweep
    --resume`` on a copy finishes the table in pieces: a change of the row format that orphans
    them must fail here, not at the next multi-hour sweep."""
    published = {path: json.loads(path.read_text())
                 for path in sorted(PUBLISHED_ROWS.glob('*/*/row.json'))}
    assert published, f'no row.json under {PUBLISHED_ROWS}'
    for path, payload in published.items():
        row = load_row(path.parent, payload['settings'])
        assert row is not None, f'{path}: not a row that sweep --resume would keep'
        assert row.sequence_id == path.parent.name, path
    loop_closing_on = [p['row'] for p in published.values() if p['settings']['loop_closing']]
    verdicts = {c.name: c.verdict for c in check_pattern(loop_closing_on)}
    assert verdicts['terrain far harder than urban'] in ('pass', 'fail'), verdicts


def test_bar_labels_stay_plain_numbers() -> None:
    """The chart's labels: no scientific notation for the lost terrain rows' 100+ m."""
    assert [bar_text(v) for v in (0.532, 6.34, 48.07, 114.87, 1234.5)] == [
        '0.53', '6.3', '48', '115', '1234']
    assert bar_text(float('nan')) == ''
