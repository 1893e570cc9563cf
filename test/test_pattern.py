"""The Table-3 pattern checks (issue 9) on made-up sweep rows, and the script over sweep.json."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from vslam_weather_ros.evaluation.pattern import check_pattern, other_runs_crashed

SCRIPT = Path(__file__).resolve().parent.parent / 'scripts' / 'check_table3_pattern'


def _row(seq: str, err: float | None, coverage: float = 1.0, new_maps: int = 0,
         crash: str = '', false_loops: int | None = 0) -> dict:
    return {'sequence_id': seq, 'paper_metric_m': err, 'coverage': coverage,
            'new_maps': new_maps, 'crash': crash, 'loops': 0, 'false_loops': false_loops}


def paper_like() -> list[dict]:
    rows = [_row('urban_default', 1.0), _row('urban_fog_100', 2.2), _row('urban_dust_100', 1.5),
            _row('terrain_default', 12.0), _row('terrain_snow', 200.0),
            _row('terrain_rain', 8.0), _row('terrain_leaves', 30.0)]
    rows += [_row(f'terrain_fog_{lv}', e) for lv, e in ((25, 10.0), (50, 45.0), (75, 60.0),
                                                        (100, 80.0))]
    rows += [_row('terrain_dust_25', 11.0), _row('terrain_dust_50', 17.0),
             _row('terrain_dust_75', None, 0.1), _row('terrain_dust_100', 50.0, 0.6, 2)]
    return rows


def test_the_papers_pattern_passes() -> None:
    checks = check_pattern(paper_like())
    assert [c.verdict for c in checks] == ['pass'] * 6 + ['info'] * 2, [c.line() for c in checks]
    assert '0.67x (paper 0.62x)' in checks[-2].detail


def test_each_departure_fails_its_check() -> None:
    rows = {r['sequence_id']: r for r in paper_like()}
    rows['urban_fog_100'] = _row('urban_fog_100', 2.2, new_maps=1)      # a map reset
    rows['terrain_fog_75'] = _row('terrain_fog_75', 40.0)               # not rising
    rows['terrain_dust_50'] = _row('terrain_dust_50', 17.0, crash='ORB-SLAM3 crash (SIGABRT)')
    rows['terrain_default'] = _row('terrain_default', 4.0)              # only 4x urban
    rows['terrain_snow'] = _row('terrain_snow', 3.0)
    checks = {c.name: c for c in check_pattern(list(rows.values()))}
    assert [c.verdict for c in checks.values()][:5] == ['fail'] * 5, checks
    # a crash is not a loss of track: the line says which one ended the run
    assert checks['terrain dust 25/50 tracked, 75/100 lost'].detail == (
        'dust_25 tracked, dust_50 aborted, dust_75 lost, dust_100 lost')
    assert 'new maps 1)' in checks['urban tracked, <= 2.5x urban_default'].detail


def test_a_loop_closed_mid_route_fails_and_undated_rows_cannot_pass() -> None:
    rows = {r['sequence_id']: r for r in paper_like()}
    rows['urban_fog_100'] = _row('urban_fog_100', 2.2, false_loops=1)
    check = {c.name: c for c in check_pattern(list(rows.values()))}['no loop closed mid-route']
    assert check.verdict == 'fail' and 'false loops: urban_fog_100 (1)' in check.detail, check
    rows['urban_fog_100'] = _row('urban_fog_100', 2.2, false_loops=None)  # a row before dating
    check = {c.name: c for c in check_pattern(list(rows.values()))}['no loop closed mid-route']
    assert check.verdict == 'pass', check  # no loop at all: none mid-route either
    rows['urban_fog_100']['loops'] = 1
    check = {c.name: c for c in check_pattern(list(rows.values()))}['no loop closed mid-route']
    assert check.verdict == 'info' and '1 rows with loops not dated' in check.detail, check


def test_a_false_loop_in_a_run_other_than_the_rows_fails_too() -> None:
    """The row's run (the median) closed none, another run did: the catalog still aliases."""
    rows = {r['sequence_id']: r for r in paper_like()}
    rows['urban_fog_100'] = dict(_row('urban_fog_100', 2.2), false_loops_per_run=[0, 1, 0],
                                 loop_frames_per_run=[[], [1210], []])
    check = {c.name: c for c in check_pattern(list(rows.values()))}['no loop closed mid-route']
    assert check.verdict == 'fail' and 'urban_fog_100 (runs 0 / 1 / 0)' in check.detail, check
    rows['urban_fog_100']['false_loops_per_run'] = [0, 0, 0]
    check = {c.name: c for c in check_pattern(list(rows.values()))}['no loop closed mid-route']
    assert check.verdict == 'pass', check


def test_an_aborted_row_counts_as_lost_and_says_so() -> None:
    rows = {r['sequence_id']: r for r in paper_like()}
    abort = 'ORB-SLAM3 crash (SIGABRT) at frame 645: SO3::exp failed!'
    rows['urban_dust_100'] = _row('urban_dust_100', 0.5, coverage=0.23, crash=abort)
    rows['terrain_dust_75'] = _row('terrain_dust_75', 3.0, coverage=0.3, crash=abort)
    checks = {c.name: c for c in check_pattern(list(rows.values()))}
    urban = checks['urban tracked, <= 2.5x urban_default']
    assert urban.verdict == 'fail' and 'urban_dust_100 (0.50 m, coverage 0.23, new maps 0, ' \
        'aborted)' in urban.detail, urban.detail
    dust = checks['terrain dust 25/50 tracked, 75/100 lost']
    assert dust.verdict == 'pass' and 'dust_75 aborted' in dust.detail, dust.detail


def test_script_reports_missing_rows_and_exit_code(tmp_path: Path) -> None:
    (tmp_path / 'sweep.json').write_text(json.dumps({'rows': paper_like()}))
    ok = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.count('PASS') == 6, ok.stdout + ok.stderr
    (tmp_path / 'sweep.json').write_text(json.dumps({'rows': paper_like()[:3]}))
    bad = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / 'sweep.json')],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and 'MISSING terrain fog rises' in bad.stdout, bad.stdout


def test_script_joins_sweeps_that_split_the_catalog(tmp_path: Path) -> None:
    rows = paper_like()
    for name, part in (('a', rows[:5]), ('b', rows[5:])):
        (tmp_path / name).mkdir()
        (tmp_path / name / 'sweep.json').write_text(json.dumps({'rows': part}))
    ok = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / 'a'), str(tmp_path / 'b')],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.count('PASS') == 6, ok.stdout + ok.stderr
    twice = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / 'a'),
                            str(tmp_path / 'a')], capture_output=True, text=True, timeout=60)
    assert twice.returncode == 1 and 'urban_default is also in' in twice.stderr, twice.stderr
    (tmp_path / 'b' / 'sweep.json').write_text(json.dumps({'rows': rows[5:],
                                                           'loop_closing': False}))
    (tmp_path / 'a' / 'sweep.json').write_text(json.dumps({'rows': rows[:5], 'title': 'A',
                                                           'loop_closing': True}))
    mixed = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / 'a'), str(tmp_path / 'b')],
                           capture_output=True, text=True, timeout=60)
    assert mixed.returncode == 1 and 'with loop closing off' in mixed.stderr, mixed.stderr
    assert f'# {tmp_path / "a" / "sweep.json"}: A' in mixed.stdout  # what was read is named


def test_a_median_row_whose_other_runs_crashed_is_still_tracked() -> None:
    """The sweep notes "1 of 3 runs crashed" on a median row that itself ran to the end."""
    rows = {r['sequence_id']: r for r in paper_like()}
    rows['urban_default'] = _row('urban_default', 1.0, crash=other_runs_crashed(1, 3))
    checks = {c.name: c.verdict for c in check_pattern(list(rows.values()))}
    assert checks['urban tracked, <= 2.5x urban_default'] == 'pass', checks
    rows['urban_default'] = _row('urban_default', 1.0, crash='ORB-SLAM3 crash (SIGABRT) at 9')
    checks = {c.name: c.verdict for c in check_pattern(list(rows.values()))}
    assert checks['urban tracked, <= 2.5x urban_default'] == 'fail', checks


def test_lost_fog_rows_are_ranked_by_the_route_they_lost_not_their_metres() -> None:
    """Whole terrain routes, 2026-12-20: fog 50/75/100 lost at coverage 0.64/0.24/0.11 with
    134/129/129 m, the offset between disconnected maps; ranking those metres failed a pattern
    that coverage shows rising.  A lost row is worse than a tracked one whatever its metres."""
    rows = {r['sequence_id']: r for r in paper_like()}
    abort = 'ORB-SLAM3 crash (SIGABRT) at frame 2479: SO3::exp failed!'
    rows['terrain_default'] = _row('terrain_default', 5.78)
    rows['terrain_fog_25'] = _row('terrain_fog_25', 2.31, coverage=0.76, crash=abort)
    for level, err, coverage, maps in ((50, 134.45, 0.64, 7), (75, 128.64, 0.24, 12),
                                       (100, 129.04, 0.11, 4)):
        rows[f'terrain_fog_{level}'] = _row(f'terrain_fog_{level}', err, coverage, maps)

    def fog() -> object:
        checks = {c.name: c for c in check_pattern(list(rows.values()))}
        return checks['terrain fog rises, >= 3x from fog 50']

    check = fog()
    assert check.verdict == 'pass', check.line()
    assert check.detail.startswith('aborted (2.31 m, coverage 0.76) / lost (134.45 m, '
                                   'coverage 0.64)'), check.detail
    assert check.detail.endswith('lost at 50, 75, 100 % (the paper tracked every fog level)')
    rows['terrain_fog_75'] = _row('terrain_fog_75', 128.64, 0.70, 12)  # lost less than 50 %
    assert fog().verdict == 'fail'
    rows['terrain_fog_75'] = _row('terrain_fog_75', 12.0)  # tracked after a lost 50 %
    assert fog().verdict == 'fail'
    rows['terrain_fog_50'] = _row('terrain_fog_50', 11.0)  # tracked, but under 3x default
    assert fog().verdict == 'fail'


def test_urban_ratios_as_tracked_are_reported_beside_the_check() -> None:
    rows = {r['sequence_id']: r for r in paper_like()}
    # The clear run's end loop brought it from 0.78 to 0.5 m; fog 100 closed none (1.27 m).
    rows['urban_default'] = dict(_row('urban_default', 0.5), online_paper_metric_m=0.78)
    rows['urban_fog_100'] = dict(_row('urban_fog_100', 1.27),
                                 note='median of 3 runs; online (as tracked) 1.27 m')
    checks = {c.name: c for c in check_pattern(list(rows.values()))}
    assert checks['urban tracked, <= 2.5x urban_default'].verdict == 'fail'
    info = checks['urban as tracked (before loop corrections), x urban_default']
    assert info.verdict == 'info'
    assert 'worst urban_fog_100 1.63x over 1 rows' in info.detail, info.detail
    assert '0.78 m as tracked, 0.50 m final' in info.detail and 'over 2.5x' not in info.detail
    rows['urban_dust_100'] = dict(_row('urban_dust_100', 2.0), online_paper_metric_m=2.0)
    info = {c.name: c for c in check_pattern(list(rows.values()))}[info.name]
    assert info.detail.endswith('over 2.5x: urban_dust_100'), info.detail
