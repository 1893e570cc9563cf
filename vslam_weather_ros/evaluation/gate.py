"""A pass/fail verdict on an evaluation, for CI: ``--fail-above mean=2.0,ate_rmse=1.5``.

A CI job needs an exit code, not a report to read: :func:`check` compares the scalars of an
:class:`~vslam_weather_ros.evaluation.metrics.EvaluationResult` with limits and returns one line
naming every metric outside its limit (value and limit), or ``None``.  A metric that is not a
number (too few poses to compute it) fails: a gate must never pass on missing data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable

from vslam_weather_ros.errors import EvaluationError
from vslam_weather_ros.evaluation.metrics import EvaluationResult

#: Metrics ``--fail-above`` accepts: name -> (value, unit, what it is).
METRICS: dict[str, tuple[Callable[[EvaluationResult], float], str, str]] = {
    'mean': (lambda r: r.start_error_m.mean, 'm', 'paper metric: mean start-anchored error'),
    'median': (lambda r: r.start_error_m.median, 'm', 'median start-anchored error'),
    'max': (lambda r: r.start_error_m.max, 'm', 'largest start-anchored error'),
    'final': (lambda r: r.final_error_m, 'm', 'error at the last matched frame'),
    'drift': (lambda r: r.drift_m_per_100m, 'm/100m', 'final error per 100 m of path'),
    'ate_rmse': (lambda r: r.ate_m.rmse, 'm', 'ATE RMSE after alignment'),
    'ate_mean': (lambda r: r.ate_m.mean, 'm', 'ATE mean after alignment'),
    'ate_max': (lambda r: r.ate_m.max, 'm', 'largest ATE after alignment'),
}


@dataclass(frozen=True)
class Gate:
    """Limits: ``fail_above`` metric -> largest value that passes; coverage at least."""

    fail_above: dict[str, float] = field(default_factory=dict)
    min_coverage: float | None = None

    def __post_init__(self) -> None:
        for name, limit in self.fail_above.items():
            if name not in METRICS:
                raise EvaluationError(f'unknown metric {name!r}; one of {", ".join(METRICS)}')
            if not math.isfinite(limit) or limit < 0:
                raise EvaluationError(f'{name}={limit}: the limit must be a number >= 0')
        if self.min_coverage is not None and not 0.0 <= self.min_coverage <= 1.0:
            raise EvaluationError(f'min coverage {self.min_coverage}: a fraction in [0, 1]')

    @property
    def active(self) -> bool:
        return bool(self.fail_above) or self.min_coverage is not None


def parse_fail_above(text: str) -> dict[str, float]:
    """``mean=2.0,ate_rmse=1.5`` -> {'mean': 2.0, 'ate_rmse': 1.5}; EvaluationError if bad."""
    limits: dict[str, float] = {}
    for item in (part.strip() for part in text.split(',')):
        if not item:
            continue
        name, sep, value = item.partition('=')
        name = name.strip()
        if not sep or not name or not value.strip():
            raise EvaluationError(f'{item!r}: expected METRIC=LIMIT, e.g. mean=2.0')
        if name in limits:
            raise EvaluationError(f'{name} given twice')
        try:
            limits[name] = float(value)
        except ValueError:
            raise EvaluationError(f'{item!r}: {value.strip()!r} is not a number') from None
    if not limits:
        raise EvaluationError('no METRIC=LIMIT given')
    Gate(limits)  # validates names and values
    return limits


def _fmt(value: float) -> str:
    return f'{value:.4g}'


def check(result: EvaluationResult, gate: Gate) -> str | None:
    """``None`` when every limit holds, else one line naming each metric that failed."""
    failed = []
    for name, limit in gate.fail_above.items():
        value_of, unit, _ = METRICS[name]
        value = float(value_of(result))
        if not value <= limit:  # NaN fails too
            failed.append(f'{name} {_fmt(value)} {unit} > {_fmt(limit)} {unit}')
    if gate.min_coverage is not None and not result.coverage >= gate.min_coverage:
        failed.append(f'coverage {_fmt(result.coverage)} < {_fmt(gate.min_coverage)}')
    return '; '.join(failed) if failed else None


def describe(result: EvaluationResult, gate: Gate) -> str:
    """The passing values against their limits (the line a passing CI run prints)."""
    parts = [f'{name} {_fmt(float(METRICS[name][0](result)))} <= {_fmt(limit)}'
             for name, limit in gate.fail_above.items()]
    if gate.min_coverage is not None:
        parts.append(f'coverage {_fmt(result.coverage)} >= {_fmt(gate.min_coverage)}')
    return ', '.join(parts)
