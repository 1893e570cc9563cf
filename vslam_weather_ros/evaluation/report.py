"""Write an :class:`EvaluationResult` as files a person and a script can read.

``metrics.json`` (all scalars, the definitions' names), ``per_frame.csv`` (one row per
associated frame), ``top_view.png`` (both trajectories from above, the estimate both anchored at
the ground-truth start, as the paper scores it, and Umeyama-aligned) and
``error_over_distance.png``.  Plots use matplotlib's Agg backend so they work headless in CI.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from vslam_weather_ros.errors import EvaluationError
from vslam_weather_ros.evaluation.metrics import EvaluationResult

JSON_NAME = 'metrics.json'
CSV_NAME = 'per_frame.csv'
TOP_VIEW_NAME = 'top_view.png'
ERROR_PLOT_NAME = 'error_over_distance.png'


def atomic_write_text(path: Path, text: str) -> Path:
    """Write via a hidden temporary name and rename: readers never see half a file."""
    tmp = path.with_name(f'.{path.name}.partial')
    tmp.write_text(text)
    tmp.replace(path)
    return path


def json_safe(value: Any) -> Any:
    """NaN/inf -> None (JSON ``null``): Python's ``NaN`` token is not JSON (jq, JS reject it).

    Undefined metrics (drift over a path of 0 m, no RPE pairs) are NaN in the result.
    """
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


def write_json(path: Path, result: EvaluationResult, extra: dict[str, Any] | None = None) -> Path:
    data = json_safe({**(extra or {}), **result.summary()})
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + '\n')
    return path


def write_per_frame_csv(path: Path, result: EvaluationResult) -> Path:
    tmp = path.with_name(f'.{path.name}.partial')
    with tmp.open('w', newline='') as out:
        writer = csv.writer(out)
        writer.writerow(['stamp_ns', 'distance_m', 'gt_x', 'gt_y', 'gt_z', 'est_x', 'est_y',
                         'est_z', 'start_error_m', 'aligned_x', 'aligned_y', 'aligned_z',
                         'ate_error_m'])
        for k in range(len(result.stamps_ns)):
            writer.writerow([int(result.stamps_ns[k]), f'{result.distance_m[k]:.6f}',
                             *(f'{v:.6f}' for v in result.gt_positions_m[k]),
                             *(f'{v:.6f}' for v in result.est_anchored_m[k]),
                             f'{result.start_errors_m[k]:.6f}',
                             *(f'{v:.6f}' for v in result.est_aligned_m[k]),
                             f'{result.ate_errors_m[k]:.6f}'])
    tmp.replace(path)
    return path


def pyplot():  # noqa: ANN201 - matplotlib.pyplot
    """The pyplot module on the Agg backend (headless: CI has no display)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:  # noqa: ANN001 - matplotlib Figure
    """Lay out, save atomically (temp name + rename) and free the figure."""
    fig.tight_layout()
    tmp = path.with_name(f'.{path.name}.partial.png')
    fig.savefig(tmp)
    pyplot().close(fig)
    tmp.replace(path)
    return path


def plot_top_view(path: Path, result: EvaluationResult, title: str = '') -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=100)
    gt_all = result.gt_all_positions_m
    ax.plot(gt_all[:, 0], gt_all[:, 1], color='0.75', lw=3, label='ground truth (all frames)')
    ax.plot(result.gt_positions_m[:, 0], result.gt_positions_m[:, 1], color='k', lw=1.5,
            label='ground truth (matched)')
    ax.plot(result.est_anchored_m[:, 0], result.est_anchored_m[:, 1], color='tab:red', lw=1.2,
            label=f'estimate, start-anchored (mean {result.paper_error_m:.2f} m)')
    ax.plot(result.est_aligned_m[:, 0], result.est_aligned_m[:, 1], color='tab:blue', lw=1,
            ls='--', label=f'estimate, Umeyama-aligned (RMSE {result.ate_m.rmse:.2f} m)')
    ax.plot(*result.gt_positions_m[0, :2], 'go', label='start')
    ax.set_xlabel('x (m, map: forward at start)')
    ax.set_ylabel('y (m, map: left at start)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='best')
    ax.set_title(title or 'top view')
    return save_figure(fig, path)


def plot_error_over_distance(path: Path, result: EvaluationResult, title: str = '') -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=100)
    ax.plot(result.distance_m, result.start_errors_m, color='tab:red',
            label='start-anchored (paper metric)')
    ax.plot(result.distance_m, result.ate_errors_m, color='tab:blue', ls='--',
            label='after SE(3) alignment' if not result.config.correct_scale
            else 'after Sim(3) alignment')
    for gap in result.gaps:
        ax.axvline(np.interp(gap.start_ns, result.stamps_ns, result.distance_m), color='0.5',
                   ls=':', lw=1)
    ax.set_xlabel('distance travelled (m)')
    ax.set_ylabel('position error (m)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f'coverage {100 * result.coverage:.1f} %')
    return save_figure(fig, path)


def write_report(out_dir: Path | str, result: EvaluationResult, *, title: str = '',
                 extra: dict[str, Any] | None = None, plots: bool = True) -> dict[str, Path]:
    """All report files into ``out_dir`` (created); returns them by kind."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise EvaluationError(f'{out}: cannot create report folder: {err}') from err
    files = {'json': write_json(out / JSON_NAME, result, extra),
             'csv': write_per_frame_csv(out / CSV_NAME, result)}
    if plots:
        files['top_view'] = plot_top_view(out / TOP_VIEW_NAME, result, title)
        files['error_plot'] = plot_error_over_distance(out / ERROR_PLOT_NAME, result, title)
    return files


def format_summary(result: EvaluationResult) -> str:
    """The few lines the CLI prints."""
    lines = [
        f'frames: {result.matched}/{result.gt_frames} ground-truth frames have an estimate '
        f'(coverage {100 * result.coverage:.1f} %, {len(result.gaps)} gap(s))',
        f'path: {result.path_length_m:.1f} m in {result.duration_s:.1f} s',
        f'paper metric (mean error, start-anchored, no alignment): '
        f'{result.paper_error_m:.3f} m',
        f'final error: {result.final_error_m:.3f} m = ' + (
            f'{result.drift_m_per_100m:.2f} m per 100 m' if np.isfinite(result.drift_m_per_100m)
            else 'no drift rate (no ground-truth path)'),
        f'ATE ({"Sim(3)" if result.config.correct_scale else "SE(3)"}-aligned): '
        f'RMSE {result.ate_m.rmse:.3f} m, mean {result.ate_m.mean:.3f}, '
        f'median {result.ate_m.median:.3f}, max {result.ate_m.max:.3f}',
    ]
    for r in result.rpe:
        lines.append(f'RPE {r.delta_m:g} m ({r.pairs} pairs): {r.translation_m.mean:.3f} m '
                     f'({r.translation_percent:.2f} %), {r.rotation_deg.mean:.3f} deg')
    for g in result.gaps[:5]:
        lines.append(f'  no estimate for frames {g.first_index}..{g.end_index - 1} '
                     f'({g.frames} frames from {g.start_ns} ns)')
    if len(result.gaps) > 5:
        lines.append(f'  ... {len(result.gaps) - 5} more gap(s), see metrics.json')
    return '\n'.join(lines)
