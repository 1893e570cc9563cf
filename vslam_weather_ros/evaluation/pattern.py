"""Does a sweep show the paper's Table-3 pattern?  The checks of issue 9, on ``sweep.json`` rows.

What counts is the pattern, not another engine's metres: how much each weather hurts relative to
clear weather in the same world, which runs stay tracked and which are lost.  Each check is
``pass``, ``fail`` or ``missing`` (a sequence it needs is not in the sweep); terrain rain and
leaves are only reported beside the paper's ratios.
"""

from __future__ import annotations

from dataclasses import dataclass
import re
from typing import Any, Mapping, Sequence

from vslam_weather_ros.evaluation.table import AS_TRACKED_NOTE

#: Thresholds (documented in docs/evaluation.md): urban worst case is the paper's 2.2x (fog 100)
#: with some margin; "far harder" terrain is set at 5x (paper 12x); terrain fog from 50 % on at
#: 3x (paper 3.7-6.7x; a lost row counts as more, see :func:`_harm`); tracked = coverage >= 0.95
#: and no new map.
URBAN_MAX_RATIO = 2.5
TERRAIN_MIN_RATIO = 5.0
TERRAIN_FOG_MIN_RATIO = 3.0
TRACKED_COVERAGE = 0.95
#: Paper ratios to terrain_default reported (not checked) for these.
REPORTED = {'terrain_rain': 13.03 / 20.93, 'terrain_leaves': 49.37 / 20.93}


@dataclass(frozen=True)
class Check:
    name: str
    verdict: str  # 'pass' | 'fail' | 'missing' | 'info'
    detail: str

    def line(self) -> str:
        return f'{self.verdict.upper():7s} {self.name}: {self.detail}'


#: ``crash`` of a median row whose own run did not crash (:func:`other_runs_crashed`).
OTHER_RUNS_CRASHED = re.compile(r'^\d+ of \d+ runs crashed$')


def other_runs_crashed(crashes: int, runs: int) -> str:
    """What the sweep writes as ``crash`` when only runs other than the median one died."""
    return f'{crashes} of {runs} runs crashed'


def _state(row: Mapping[str, Any]) -> str:
    """``tracked`` (scored, covered, one map), ``aborted`` or ``lost``.

    ``aborted`` is a row whose own run ORB-SLAM3 ended by crashing (others may have crashed
    without it): it fails the checks as a lost one does, but on whole routes the upstream
    ``SO3::exp`` abort, not the weather, is what ended it, and the checks' lines must say so.
    """
    crash = row.get('crash') or ''
    if crash and not OTHER_RUNS_CRASHED.match(crash):
        return 'aborted'
    tracked = (row.get('paper_metric_m') is not None
               and row.get('coverage', 0.0) >= TRACKED_COVERAGE and not row.get('new_maps'))
    return 'tracked' if tracked else 'lost'


def check_pattern(rows: Sequence[Mapping[str, Any]]) -> list[Check]:
    """All checks, in the issue's order."""
    by_id = {r['sequence_id']: r for r in rows}
    err = {k: r.get('paper_metric_m') for k, r in by_id.items()}
    state = {k: _state(r) for k, r in by_id.items()}
    out: list[Check] = []

    def need(name: str, ids: Sequence[str]) -> bool:
        missing = [i for i in ids if i not in by_id]
        if missing:
            out.append(Check(name, 'missing', f'no row for {", ".join(missing)}'))
        return not missing

    urban = sorted(k for k in by_id if k.startswith('urban_'))
    if need('urban tracked, <= 2.5x urban_default', ['urban_default']) and urban:
        base = err['urban_default']
        bad = [f'{k} ({_fmt(err[k])} m, coverage {by_id[k].get("coverage", 0):.2f}, '
               f'new maps {by_id[k].get("new_maps") or 0}'
               f'{", aborted" if state[k] == "aborted" else ""})' for k in urban
               if state[k] != 'tracked' or base is None or err[k] > URBAN_MAX_RATIO * base]
        out.append(Check('urban tracked, <= 2.5x urban_default', 'fail' if bad else 'pass',
                         f'{len(urban) - len(bad)}/{len(urban)} ok' +
                         (f'; not: {"; ".join(bad)}' if bad else '')))
        as_tracked = _as_tracked_ratios(by_id, urban)
        if as_tracked is not None:
            out.append(as_tracked)
    if need('terrain far harder than urban', ['urban_default', 'terrain_default']):
        u, t = err['urban_default'], err['terrain_default']
        ok = u is not None and t is not None and t >= TERRAIN_MIN_RATIO * u
        out.append(Check('terrain far harder than urban', 'pass' if ok else 'fail',
                         f'terrain {_fmt(t)} m vs urban {_fmt(u)} m (need >= '
                         f'{TERRAIN_MIN_RATIO:g}x; paper 12.2x)'))
    fog = [f'terrain_fog_{lv}' for lv in (25, 50, 75, 100)]
    if need('terrain fog rises, >= 3x from fog 50', ['terrain_default', *fog]):
        t = err['terrain_default']
        harm = [_harm(by_id[k], state[k]) for k in fog]
        rising = all(a is not None and b is not None and b >= a for a, b in zip(harm, harm[1:]))
        strong = t is not None and all(
            h is not None and (h[0] == 1 or h[1] >= TERRAIN_FOG_MIN_RATIO * t) for h in harm[1:])
        lost = [k[12:] for k, h in zip(fog, harm) if h is not None and h[0] == 1]
        out.append(Check('terrain fog rises, >= 3x from fog 50',
                         'pass' if rising and strong else 'fail',
                         ' / '.join(_harm_text(by_id[k], state[k]) for k in fog)
                         + f' vs default {_fmt(t)} m'
                         + (f'; lost at {", ".join(lost)} % (the paper tracked every fog level)'
                            if lost else '')))
    dust = [f'terrain_dust_{lv}' for lv in (25, 50, 75, 100)]
    if need('terrain dust 25/50 tracked, 75/100 lost', dust):
        states = [state[k] for k in dust]
        ok = states[:2] == ['tracked', 'tracked'] and 'tracked' not in states[2:]
        out.append(Check('terrain dust 25/50 tracked, 75/100 lost', 'pass' if ok else 'fail',
                         ', '.join(f'{k[8:]} {s}' for k, s in zip(dust, states))))
    if need('terrain_snow worse than terrain_default', ['terrain_default', 'terrain_snow']):
        t, s = err['terrain_default'], err['terrain_snow']
        ok = s is None or (t is not None and s > t)  # lost counts as worse
        out.append(Check('terrain_snow worse than terrain_default', 'pass' if ok else 'fail',
                         f'{_fmt(s)} m vs {_fmt(t)} m (paper 17x)'))
    out.append(_false_loop_check(rows))
    for k, paper in REPORTED.items():
        if k in by_id and 'terrain_default' in by_id:
            t = err['terrain_default']
            ratio = err[k] / t if err[k] is not None and t else None
            out.append(Check(f'{k} ratio', 'info', f'{_fmt(ratio)}x (paper {paper:.2f}x)'))
    return out


def as_tracked_m(row: Mapping[str, Any]) -> float | None:
    """The row's error on the poses as tracked: its field, or (older rows) its note."""
    value = row.get('online_paper_metric_m')
    if value is not None:
        return float(value)
    found = _AS_TRACKED_IN_NOTE.search(row.get('note') or '')
    return float(found.group(1)) if found else None


_AS_TRACKED_IN_NOTE = re.compile(
    re.escape(AS_TRACKED_NOTE.split('{')[0]) + r'(\d+(?:\.\d+)?)')


def _as_tracked_ratios(by_id: Mapping[str, Mapping[str, Any]],
                       urban: Sequence[str]) -> Check | None:
    """Urban ratios on the poses as tracked (info): the urban check without loop corrections.

    Why: on our urban route the clear run closes the route's end loop in some runs and the
    loop's correction lowers its final error (0.78 -> 0.50 m on world 1e2a46d7), while the
    weather runs that miss it keep theirs; the paper-metric ratio then mixes the weather with
    that one loop.  Reported beside the check, never instead of it.
    """
    base = as_tracked_m(by_id['urban_default'])
    tracked = {k: as_tracked_m(by_id[k]) for k in urban if k != 'urban_default'}
    tracked = {k: v for k, v in tracked.items() if v is not None}
    if not base or not tracked:
        return None
    worst = max(tracked, key=lambda k: tracked[k])
    over = sorted(k for k, v in tracked.items() if v > URBAN_MAX_RATIO * base)
    return Check('urban as tracked (before loop corrections), x urban_default', 'info',
                 f'worst {worst} {tracked[worst] / base:.2f}x over {len(tracked)} rows '
                 f'(urban_default {_fmt(base)} m as tracked, '
                 f'{_fmt(by_id["urban_default"].get("paper_metric_m"))} m final)'
                 + (f'; over {URBAN_MAX_RATIO:g}x: {", ".join(over)}' if over else ''))


def _false_loop_check(rows: Sequence[Mapping[str, Any]]) -> Check:
    """No loop detected where the route does not come back (issue 9: no perceptual aliasing).

    A row without any loop has none mid-route; the loops of rows made before they were dated
    (``false_loops`` None) are unknown, and with any of those the check is ``info`` unless a
    dated row already fails it.  Where a row records every run's (``false_loops_per_run``,
    since 2026-12-22) a false loop in any run fails it, not only one in the row's run.
    """
    name = 'no loop closed mid-route'
    known = [r for r in rows if r.get('false_loops') is not None or r.get('loops') == 0]
    false = [f'{r["sequence_id"]} ({_false_loops_text(r)})' for r in known
             if _false_loop_count(r)]
    undated = len(rows) - len(known)
    detail = (f'{len(known) - len(false)}/{len(known)} rows without one'
              + (f'; false loops: {", ".join(false)}' if false else '')
              + (f'; {undated} rows with loops not dated (made before 2026-12-21)'
                 if undated else ''))
    verdict = 'fail' if false else 'pass' if known and not undated else 'info'
    return Check(name, verdict, detail)


def _false_loop_count(row: Mapping[str, Any]) -> int:
    """False loops over every run where the row has them, else the row's run's."""
    per_run = row.get('false_loops_per_run')
    return sum(per_run) if per_run else int(row.get('false_loops') or 0)


def _false_loops_text(row: Mapping[str, Any]) -> str:
    """``2`` (the row's run), or ``runs 0 / 1 / 0`` where every run's count is known."""
    per_run = row.get('false_loops_per_run')
    if per_run and len(per_run) > 1:
        return 'runs ' + ' / '.join(str(n) for n in per_run)
    return str(row.get('false_loops'))


def _harm(row: Mapping[str, Any], state: str) -> tuple[int, float] | None:
    """How much a weather hurt, comparable across tracked and lost rows.

    A lost row is worse than any tracked one, and of two lost rows the one that lost more of
    the route is worse.  Their metres are not compared: a lost run's error is the offset
    between disconnected maps (~130 m on every lost whole terrain route, 2026-12-20: fog 50 /
    75 / 100 gave 134 / 129 / 129 m at coverage 0.64 / 0.24 / 0.11).  A row aborted by the
    upstream crash without having lost its map is ranked by the error it had until then.
    """
    error = row.get('paper_metric_m')
    if state == 'lost' or (state == 'aborted' and row.get('new_maps')):
        return (1, 1.0 - float(row.get('coverage') or 0.0))
    return None if error is None else (0, float(error))


def _harm_text(row: Mapping[str, Any], state: str) -> str:
    if state == 'tracked':
        return f'{_fmt(row.get("paper_metric_m"))} m'
    return f'{state} ({_fmt(row.get("paper_metric_m"))} m, coverage {row.get("coverage", 0):.2f})'


def _fmt(value: float | None) -> str:
    return 'lost' if value is None else f'{value:.2f}'
