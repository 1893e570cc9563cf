"""The weather-sweep report in the shape of the paper's Table 3 (Markdown, CSV, bar chart).

Rows are weather families (default, snow, rain, leaves, fog, dust), columns the two worlds; a
cell lists the paper metric (mean start-anchored error, m) for each level present, ``/``
separated as in the paper, ``lost`` where the SLAM gave too few poses to score, and a ``*``
where it scored but lost track for part of the run.  The paper's ORB-SLAM3 numbers are kept
beside ours for reference (same metric; our segments may be shorter: see ``path_m``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Sequence

from vslam_weather_ros.catalog import FAMILIES, parse_sequence_id
from vslam_weather_ros.evaluation.report import pyplot, save_figure

#: Podtikhov & Saveliev (2024), Table 3: ORB-SLAM3 stereo mean localisation error (m); None =
#: tracking lost.  Keys are canonical catalog ids.
PAPER_TABLE3: dict[str, float | None] = {
    'urban_default': 1.71, 'terrain_default': 20.93,
    'urban_snow': 2.38, 'urban_snow_25': 2.08, 'urban_snow_50': 1.22, 'urban_snow_75': 1.39,
    'urban_snow_100': 2.13, 'terrain_snow': 357.86,
    'urban_rain': 1.94, 'urban_rain_25': 1.76, 'urban_rain_50': 1.83, 'urban_rain_75': 1.91,
    'urban_rain_100': 2.46, 'terrain_rain': 13.03,
    'urban_leaves': 1.65, 'urban_leaves_25': 1.44, 'urban_leaves_50': 2.03,
    'urban_leaves_75': 1.24, 'urban_leaves_100': 0.87, 'terrain_leaves': 49.37,
    'urban_fog_25': 2.05, 'urban_fog_50': 1.70, 'urban_fog_75': 1.54, 'urban_fog_100': 3.76,
    'terrain_fog_25': 17.3, 'terrain_fog_50': 78.15, 'terrain_fog_75': 106.38,
    'terrain_fog_100': 140.83,
    'urban_dust_25': 1.28, 'urban_dust_50': 1.84, 'urban_dust_75': 1.97, 'urban_dust_100': 2.68,
    'terrain_dust_25': 18.73, 'terrain_dust_50': 29.67, 'terrain_dust_75': None,
    'terrain_dust_100': None,
}

WORLD_ORDER = ('urban', 'terrain')
#: How a row's note gives :attr:`SweepRow.online_paper_metric_m` (``online (as tracked) 0.78
#: m``); rows written before that field existed carry it only there.
AS_TRACKED_NOTE = 'online (as tracked) {:.2f} m'
CSV_FIELDS = ('sequence_id', 'world', 'family', 'level', 'status', 'paper_metric_m',
              'final_error_m', 'drift_m_per_100m', 'ate_rmse_m', 'coverage', 'frames',
              'matched', 'lost_frames', 'path_m', 'paper_orbslam3_m', 'ratio_to_default',
              'paper_ratio_to_default', 'slam_lost_frames', 'new_maps', 'loops', 'false_loops',
              'crash', 'ms_per_frame', 'baseline_vo_m', 'note')


@dataclass(frozen=True)
class SweepRow:
    """One sequence of a sweep. ``paper_metric_m`` is None when it could not be scored."""

    sequence_id: str
    paper_metric_m: float | None
    final_error_m: float | None = None
    drift_m_per_100m: float | None = None
    ate_rmse_m: float | None = None
    coverage: float = 0.0
    frames: int = 0
    matched: int = 0
    path_m: float = 0.0
    note: str = ''
    #: What the SLAM itself reported, where it does (ORB-SLAM3): frames it did not track (not
    #: initialised yet, lost, after a crash), maps it started anew, loop/merge detections, how
    #: it died, its time per frame.
    slam_lost_frames: int | None = None
    new_maps: int | None = None
    loops: int | None = None
    crash: str = ''
    ms_per_frame: float | None = None
    #: ``sweep --baseline``: the baseline VO's paper metric on the same frames (None: lost or
    #: not run).
    baseline_vo_m: float | None = None
    #: Loop detections at no revisit of the route (:mod:`.revisits`); None: not dated (other
    #: SLAMs, ORB-SLAM3 rows before 2026-12-21).
    false_loops: int | None = None
    #: ORB-SLAM3: the paper metric of the poses as tracked, before later loop corrections and
    #: bundle adjustment moved them.  Why: a clear run that closes the route's end loop is
    #: scored on corrected poses, a weather run that does not on uncorrected ones; the ratio
    #: of the two mixes the weather with that one loop (docs/evaluation.md, 2026-12-22).
    online_paper_metric_m: float | None = None
    #: ORB-SLAM3 with several runs: the frames of each run's loop and merge detections, and
    #: how many of them no revisit explains.  Why: ``loops`` and ``false_loops`` are the row's
    #: (median) run only, so a false loop in another run was invisible in the row; None:
    #: rows before 2026-12-22 (their runs' ``orbslam3.json`` files say it).
    loop_frames_per_run: list[list[int]] | None = None
    false_loops_per_run: list[int] | None = None

    @property
    def spec(self):  # noqa: ANN201 - catalog.SequenceSpec
        return parse_sequence_id(self.sequence_id)

    @property
    def status(self) -> str:
        if self.paper_metric_m is None:
            return 'lost'
        return 'partial' if self.coverage < 1.0 else 'ok'

    def cell(self) -> str:
        if self.paper_metric_m is None:
            return 'lost'
        return f'{self.paper_metric_m:.2f}' + ('*' if self.coverage < 1.0 else '')


def ratios_to_default(rows: Sequence[SweepRow]) -> dict[str, tuple[float | None, float | None]]:
    """Per id: (our error / our ``<world>_default``, paper's / paper's default), None if unknown.

    What the paper's pattern is about: how much a weather hurts relative to clear weather in the
    same world, not the absolute metres of another engine.
    """
    ours = {r.sequence_id: r.paper_metric_m for r in rows}
    out: dict[str, tuple[float | None, float | None]] = {}
    for r in rows:
        base_id = f'{r.spec.world}_default'
        base, paper_base = ours.get(base_id), PAPER_TABLE3.get(base_id)
        paper = PAPER_TABLE3.get(r.spec.id)
        mine = (r.paper_metric_m / base if r.paper_metric_m is not None and base else None)
        theirs = (paper / paper_base if paper is not None and paper_base else None)
        out[r.sequence_id] = (mine, theirs)
    return out


def tracking_table(rows: Sequence[SweepRow]) -> list[str]:
    """Markdown lines: ratio to the world's default beside the paper's, and how tracking went."""
    ratio = ratios_to_default(rows)

    def f(v: float | None, fmt: str = '.2f') -> str:
        return '' if v is None else format(v, fmt)
    baseline = any(r.baseline_vo_m is not None for r in rows)
    lines = ['| sequence | error (m) | x default | paper (m) | paper x default | coverage | '
             'lost frames | new maps | loops | crash | ms/frame |'
             + (' baseline VO (m) |' if baseline else ''),
             '|---|---|---|---|---|---|---|---|---|---|---|' + ('---|' if baseline else '')]
    for r in _sorted(rows):
        ref = PAPER_TABLE3.get(r.spec.id, math.nan)
        paper = 'lost' if ref is None else '-' if math.isnan(ref) else f'{ref:.2f}'
        mine, theirs = ratio[r.sequence_id]
        lost = r.slam_lost_frames if r.slam_lost_frames is not None else r.frames - r.matched
        lines.append(f'| {r.sequence_id} | {f(r.paper_metric_m) or "lost"} | {f(mine)} | '
                     f'{paper} | {f(theirs)} | {100 * r.coverage:.1f} % | {lost} | '
                     f'{"" if r.new_maps is None else r.new_maps} | '
                     f'{_loops_cell(r)} | {r.crash} | '
                     f'{f(r.ms_per_frame, ".1f")} |'
                     + (f' {f(r.baseline_vo_m)} |' if baseline else ''))
    return lines


def _loops_cell(row: SweepRow) -> str:
    """The row's run's loop/merge detections (``1 (1 false)``), then every run's."""
    if row.loops is None:
        return ''
    cell = f'{row.loops}' + (f' ({row.false_loops} false)' if row.false_loops else '')
    if row.loop_frames_per_run is not None and len(row.loop_frames_per_run) > 1:
        counts = ' / '.join(str(len(frames)) for frames in row.loop_frames_per_run)
        false = sum(row.false_loops_per_run or [])
        cell += f'; runs {counts}' + (f' ({false} false)' if false else '')
    return cell


def _level_label(family: str, level: int) -> str:
    return family if family == 'default' else f'{family} {level}'


def _sorted(rows: Sequence[SweepRow]) -> list[SweepRow]:
    return sorted(rows, key=lambda r: (FAMILIES.index(r.spec.family), r.spec.level,
                                       WORLD_ORDER.index(r.spec.world)))


def markdown_table(rows: Sequence[SweepRow], *, title: str = '') -> str:
    """Table 3 layout: families down, worlds across, levels joined by `` / ``."""
    cells: dict[tuple[str, str], list[str]] = {}
    paper: dict[tuple[str, str], list[str]] = {}
    levels: dict[str, set[int]] = {}
    for row in _sorted(rows):
        spec = row.spec
        key = (spec.family, spec.world)
        cells.setdefault(key, []).append(row.cell())
        ref = PAPER_TABLE3.get(spec.id, math.nan)
        paper.setdefault(key, []).append('lost' if ref is None else
                                         '-' if math.isnan(ref) else f'{ref:.2f}')
        levels.setdefault(spec.family, set()).add(spec.level)
    lines = [f'## {title}', ''] if title else []
    lines += ['| weather (levels) | urban | terrain | urban, paper | terrain, paper |',
              '|---|---|---|---|---|']
    for family in FAMILIES:
        if family not in levels:
            continue
        lv = sorted(levels[family])
        label = family if family == 'default' else f'{family} ({"/".join(map(str, lv))} %)'
        row = [cells.get((family, w)) for w in WORLD_ORDER]
        ref = [paper.get((family, w)) for w in WORLD_ORDER]
        lines.append(f'| {label} | ' + ' | '.join(' / '.join(c) if c else '' for c in row)
                     + ' | ' + ' | '.join(' / '.join(c) if c else '' for c in ref) + ' |')
    lines += ['', "Mean start-anchored position error in metres (the paper's metric, no "
              'alignment); `*` = tracking lost for part of the run, `lost` = too few poses to '
              'score. Snow/rain/leaves levels are road cover (urban only), fog/dust levels '
              'density. The paper columns are ORB-SLAM3 on the full 745/875 m routes.', '']
    lines += ['| sequence | status | error (m) | final (m) | drift (m/100 m) | ATE RMSE (m) | '
              'coverage | path (m) |', '|---|---|---|---|---|---|---|---|']
    for r in _sorted(rows):
        def f(v: float | None, fmt: str = '.2f') -> str:
            return '' if v is None else format(v, fmt)
        lines.append(f'| {r.sequence_id} | {r.status} | {f(r.paper_metric_m)} | '
                     f'{f(r.final_error_m)} | {f(r.drift_m_per_100m)} | {f(r.ate_rmse_m)} | '
                     f'{100 * r.coverage:.1f} % | {r.path_m:.1f} |')
    lines += ['', "### Tracking, and the ratio to the world's clear weather", '']
    lines += tracking_table(rows)
    return '\n'.join(lines) + '\n'


def write_csv(path: Path, rows: Sequence[SweepRow]) -> Path:
    ratio = ratios_to_default(rows)
    tmp = path.with_name(f'.{path.name}.partial')
    with tmp.open('w', newline='') as out:
        writer = csv.DictWriter(out, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for r in _sorted(rows):
            spec = r.spec
            ref = PAPER_TABLE3.get(spec.id, math.nan)
            writer.writerow({
                'sequence_id': r.sequence_id, 'world': spec.world, 'family': spec.family,
                'level': spec.level, 'status': r.status,
                'paper_metric_m': '' if r.paper_metric_m is None else f'{r.paper_metric_m:.6f}',
                'final_error_m': '' if r.final_error_m is None else f'{r.final_error_m:.6f}',
                'drift_m_per_100m': '' if r.drift_m_per_100m is None
                else f'{r.drift_m_per_100m:.6f}',
                'ate_rmse_m': '' if r.ate_rmse_m is None else f'{r.ate_rmse_m:.6f}',
                'coverage': f'{r.coverage:.6f}', 'frames': r.frames, 'matched': r.matched,
                'lost_frames': r.frames - r.matched, 'path_m': f'{r.path_m:.3f}',
                'paper_orbslam3_m': 'lost' if ref is None else '' if math.isnan(ref) else ref,
                'ratio_to_default': _opt(ratio[r.sequence_id][0]),
                'paper_ratio_to_default': _opt(ratio[r.sequence_id][1]),
                'slam_lost_frames': '' if r.slam_lost_frames is None else r.slam_lost_frames,
                'new_maps': '' if r.new_maps is None else r.new_maps,
                'loops': '' if r.loops is None else r.loops,
                'false_loops': '' if r.false_loops is None else r.false_loops, 'crash': r.crash,
                'ms_per_frame': _opt(r.ms_per_frame), 'baseline_vo_m': _opt(r.baseline_vo_m),
                'note': r.note})
    tmp.replace(path)
    return path


def _opt(value: float | None) -> str:
    return '' if value is None else f'{value:.6f}'


def bar_text(metres: float) -> str:
    """A bar's label: two significant figures, whole metres from 100 m on.

    ``.2g`` alone writes ``1.1e+02`` for the lost terrain rows' 115 m.
    """
    if math.isnan(metres):
        return ''
    return f'{metres:.0f}' if abs(metres) >= 100 else f'{metres:.2g}'


def bar_chart(path: Path, rows: Sequence[SweepRow], *, title: str = '') -> Path:
    """Error per weather condition, urban and terrain bars side by side (log scale if wide)."""
    import numpy as np

    plt = pyplot()

    ordered = _sorted(rows)
    labels: list[str] = []
    for r in ordered:
        label = _level_label(r.spec.family, r.spec.level)
        if label not in labels:
            labels.append(label)
    values = {w: [math.nan] * len(labels) for w in WORLD_ORDER}
    lost = {w: [False] * len(labels) for w in WORLD_ORDER}
    for r in ordered:
        i = labels.index(_level_label(r.spec.family, r.spec.level))
        if r.paper_metric_m is None:
            lost[r.spec.world][i] = True
        else:
            values[r.spec.world][i] = r.paper_metric_m
    finite = [v for w in WORLD_ORDER for v in values[w] if not math.isnan(v) and v > 0]
    log = bool(finite) and max(finite) / max(min(finite), 1e-9) > 50
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(labels) + 2), 4.0), dpi=100)
    x = np.arange(len(labels))
    width = 0.38
    colors = {'urban': 'tab:blue', 'terrain': 'tab:brown'}
    top = max(finite) if finite else 1.0
    for k, world in enumerate(WORLD_ORDER):
        offs = x + (k - 0.5) * width
        bars = ax.bar(offs, values[world], width, label=world, color=colors[world])
        ax.bar_label(bars, labels=[bar_text(v) for v in values[world]],
                     fontsize=7, padding=1)
        for xi, is_lost in zip(offs, lost[world]):
            if is_lost:
                ax.text(xi, top * (0.5 if log else 0.05), 'lost', rotation=90, ha='center',
                        va='bottom', fontsize=8, color=colors[world])
    if log:
        from matplotlib.ticker import FormatStrFormatter

        ax.set_yscale('log')
        ax.yaxis.set_major_formatter(FormatStrFormatter('%g'))
        ax.yaxis.set_minor_formatter(FormatStrFormatter(''))
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=30, ha='right')
    ax.set_ylabel('mean position error (m)')
    ax.set_title(title or 'localisation error per weather')
    ax.grid(axis='y', alpha=0.3)
    ax.legend()
    return save_figure(fig, path)
