"""Trajectory error metrics, defined here once (docs/evaluation.md repeats the definitions).

All metrics use the associated pairs (ground-truth pose G_i, estimate E_i), i = 0 .. M-1, in
ground-truth order, both as ``map`` -> ``base_link`` transforms.

* **Paper metric** (``start_error``; Podtikhov & Saveliev's "mean localization error"): both
  trajectories are expressed in their own first associated pose, ``G_0^-1 G_i`` and
  ``E_0^-1 E_i``; the error of frame i is the Euclidean distance of the two translations; the
  metric is their mean.  No alignment (stereo SLAM is metric), so drift counts fully.  This
  equals evo's APE (translation part) after ``align_origin``.
* **ATE**: Umeyama least-squares alignment of the estimated positions onto the ground truth,
  SE(3) (``scale = 1``) or Sim(3), then RMSE / mean / median / max of the position distances.
* **RPE** over path distance d: for every i, the j > i whose ground-truth path length from i is
  nearest to d, kept if within ``rpe_rel_tol * d``; error pose
  ``(G_i^-1 G_j)^-1 (E_i^-1 E_j)``, its translation norm (m) and rotation angle (deg).
* **Drift per 100 m**: the start-anchored error of the last associated frame, per 100 m of
  ground-truth path between the first and last associated frames.
* **Coverage**: associated ground-truth frames / all ground-truth frames; the unassociated runs
  are reported as gaps (tracking lost, not started or ended early).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from vslam_weather_ros.errors import EvaluationError
from vslam_weather_ros.evaluation.associate import (
    associate, Association, DEFAULT_TOLERANCE_NS)
from vslam_weather_ros.evaluation.trajectory import Trajectory


@dataclass(frozen=True)
class EvaluationConfig:
    """How to compare. Defaults follow the paper (no alignment) plus the usual extras."""

    tolerance_ns: int = DEFAULT_TOLERANCE_NS
    offset_ns: int = 0
    rpe_deltas_m: tuple[float, ...] = (1.0, 10.0, 100.0)
    rpe_rel_tol: float = 0.1
    correct_scale: bool = False
    crop_to_estimate: bool = False

    def __post_init__(self) -> None:
        if any(d <= 0 for d in self.rpe_deltas_m):
            raise EvaluationError(f'RPE distances {self.rpe_deltas_m} must all be > 0 m')
        if not 0 <= self.rpe_rel_tol < 1:
            raise EvaluationError(f'RPE tolerance {self.rpe_rel_tol} must be in [0, 1)')


@dataclass(frozen=True)
class ErrorStats:
    rmse: float
    mean: float
    median: float
    max: float
    min: float
    std: float

    @classmethod
    def of(cls, values: np.ndarray) -> ErrorStats:
        v = np.asarray(values, dtype=float)
        return cls(rmse=float(np.sqrt(np.mean(v * v))), mean=float(np.mean(v)),
                   median=float(np.median(v)), max=float(np.max(v)), min=float(np.min(v)),
                   std=float(np.std(v)))


@dataclass(frozen=True)
class RpeResult:
    delta_m: float
    pairs: int
    translation_m: ErrorStats
    rotation_deg: ErrorStats

    @property
    def translation_percent(self) -> float:
        return 100.0 * self.translation_m.mean / self.delta_m


@dataclass(frozen=True)
class Gap:
    """A run of ground-truth frames without an estimate (half-open index range)."""

    first_index: int
    end_index: int
    start_ns: int
    end_ns: int

    @property
    def frames(self) -> int:
        return self.end_index - self.first_index


@dataclass(frozen=True)
class Alignment:
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    degenerate: bool


@dataclass(frozen=True)
class EvaluationResult:
    """Everything :func:`evaluate` measured; per-frame arrays for reports and plots."""

    config: EvaluationConfig
    gt_frames: int
    est_poses: int
    matched: int
    coverage: float
    gaps: tuple[Gap, ...]
    path_length_m: float
    duration_s: float
    start_error_m: ErrorStats
    final_error_m: float
    drift_m_per_100m: float
    ate_m: ErrorStats
    alignment: Alignment
    rpe: tuple[RpeResult, ...]
    stamps_ns: np.ndarray = field(repr=False)
    distance_m: np.ndarray = field(repr=False)
    gt_positions_m: np.ndarray = field(repr=False)
    est_anchored_m: np.ndarray = field(repr=False)
    est_aligned_m: np.ndarray = field(repr=False)
    start_errors_m: np.ndarray = field(repr=False)
    ate_errors_m: np.ndarray = field(repr=False)
    gt_all_positions_m: np.ndarray = field(repr=False)

    @property
    def paper_error_m(self) -> float:
        """The paper's Table 3 number: mean start-anchored distance."""
        return self.start_error_m.mean

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars (no per-frame arrays)."""
        out: dict[str, Any] = {
            'paper_mean_error_m': self.paper_error_m,
            'start_anchored_error_m': asdict(self.start_error_m),
            'final_error_m': self.final_error_m,
            'drift_m_per_100m': self.drift_m_per_100m,
            'ate_m': asdict(self.ate_m),
            'alignment': {'type': 'sim3' if self.config.correct_scale else 'se3',
                          'scale': self.alignment.scale,
                          'degenerate': self.alignment.degenerate,
                          'rotation': self.alignment.rotation.tolist(),
                          'translation_m': self.alignment.translation.tolist()},
            'rpe': [{'delta_m': r.delta_m, 'pairs': r.pairs,
                     'translation_m': asdict(r.translation_m),
                     'translation_percent': r.translation_percent,
                     'rotation_deg': asdict(r.rotation_deg)} for r in self.rpe],
            'coverage': self.coverage,
            'gt_frames': self.gt_frames,
            'est_poses': self.est_poses,
            'matched': self.matched,
            'gaps': [{'first_index': g.first_index, 'end_index': g.end_index,
                      'frames': g.frames, 'start_ns': g.start_ns, 'end_ns': g.end_ns}
                     for g in self.gaps],
            'tracking_lost': bool(self.gaps),
            'path_length_m': self.path_length_m,
            'duration_s': self.duration_s,
            'config': {'tolerance_ns': self.config.tolerance_ns,
                       'offset_ns': self.config.offset_ns,
                       'rpe_deltas_m': list(self.config.rpe_deltas_m),
                       'rpe_rel_tol': self.config.rpe_rel_tol,
                       'correct_scale': self.config.correct_scale,
                       'crop_to_estimate': self.config.crop_to_estimate},
        }
        return out


# --------------------------------------------------------------------------------------------
# building blocks (public: the tests compare each with evo)

def relative_to_first(T: np.ndarray) -> np.ndarray:  # noqa: N803
    """(N, 4, 4) poses expressed in the first one: T_0^-1 T_i."""
    return np.linalg.inv(T[0]) @ T


def umeyama(src: np.ndarray, dst: np.ndarray, *, with_scale: bool) -> Alignment:
    """Least-squares ``dst ~ s R src + t`` (Umeyama 1991) for (N, 3) point sets."""
    if len(src) < 3:
        raise EvaluationError(f'alignment needs at least 3 associated poses, have {len(src)}')
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    var_s = float(np.mean(np.sum(xs * xs, axis=1)))
    scale = float(np.trace(np.diag(d) @ sign) / var_s) if with_scale and var_s > 0 else 1.0
    trans = mu_d - scale * rot @ mu_s
    degenerate = bool(d[0] <= 0 or d[1] <= 1e-12 * d[0])
    return Alignment(rot, trans, scale, degenerate)


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:  # noqa: N803
    """Angle of (..., 3, 3) rotations, via atan2 (accurate near 0 and pi, unlike arccos)."""
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin = 0.5 * np.linalg.norm(skew, axis=-1)
    cos = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.degrees(np.arctan2(sin, cos))


def rpe_pairs(distance_m: np.ndarray, delta_m: float, tol_m: float) -> np.ndarray:
    """(K, 2) index pairs (i, j): j > i with path distance from i nearest ``delta_m``."""
    pairs = []
    for i in range(len(distance_m) - 1):
        ahead = distance_m[i + 1:] - distance_m[i]
        k = int(np.argmin(np.abs(ahead - delta_m)))
        if abs(ahead[k] - delta_m) <= tol_m:
            pairs.append((i, i + 1 + k))
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def relative_pose_errors(G: np.ndarray, E: np.ndarray,  # noqa: N803
                         pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (deg) of ``(G_i^-1 G_j)^-1 (E_i^-1 E_j)`` per pair."""
    i, j = pairs[:, 0], pairs[:, 1]
    g_rel = np.linalg.inv(G[i]) @ G[j]
    e_rel = np.linalg.inv(E[i]) @ E[j]
    err = np.linalg.inv(g_rel) @ e_rel
    return np.linalg.norm(err[:, :3, 3], axis=1), rotation_angle_deg(err[:, :3, :3])


def find_gaps(matched_gt: np.ndarray, stamps_ns: np.ndarray) -> tuple[Gap, ...]:
    have = np.zeros(len(stamps_ns), dtype=bool)
    have[matched_gt] = True
    gaps = []
    i = 0
    while i < len(have):
        if have[i]:
            i += 1
            continue
        j = i
        while j < len(have) and not have[j]:
            j += 1
        end_ns = int(stamps_ns[j]) if j < len(stamps_ns) else int(stamps_ns[-1]) + 1
        gaps.append(Gap(i, j, int(stamps_ns[i]), end_ns))
        i = j
    return tuple(gaps)


# --------------------------------------------------------------------------------------------

def evaluate(gt: Trajectory, est: Trajectory,
             config: EvaluationConfig | None = None) -> EvaluationResult:
    """Associate ``est`` with ``gt`` and compute every metric of the module doc."""
    config = config or EvaluationConfig()
    if config.crop_to_estimate:
        lo = est.stamps_ns[0] + config.offset_ns - config.tolerance_ns
        hi = est.stamps_ns[-1] + config.offset_ns + config.tolerance_ns
        inside = np.nonzero((gt.stamps_ns >= lo) & (gt.stamps_ns <= hi))[0]
        if len(inside) == 0:
            raise EvaluationError("ground truth has no frame inside the estimate's time span")
        gt = gt.subset(inside)
    assoc: Association = associate(gt, est, tolerance_ns=config.tolerance_ns,
                                   offset_ns=config.offset_ns)
    if len(assoc) < 3:
        raise EvaluationError(
            f'only {len(assoc)} estimated pose(s) match the ground truth; need at least 3')
    G = assoc.gt_matched.matrices()  # noqa: N806
    E = assoc.est_matched.matrices()  # noqa: N806
    g_rel, e_rel = relative_to_first(G), relative_to_first(E)
    start_err = np.linalg.norm(g_rel[:, :3, 3] - e_rel[:, :3, 3], axis=1)
    # Estimate anchored at the ground-truth start pose, for plots in the map frame.
    est_anchored = (G[0] @ e_rel)[:, :3, 3]

    gt_pos, est_pos = G[:, :3, 3], E[:, :3, 3]
    align = umeyama(est_pos, gt_pos, with_scale=config.correct_scale)
    est_aligned = (align.scale * (align.rotation @ est_pos.T)).T + align.translation
    ate_err = np.linalg.norm(est_aligned - gt_pos, axis=1)

    distance = assoc.gt_matched.cumulative_distance_m()
    rpe = []
    for delta in config.rpe_deltas_m:
        pairs = rpe_pairs(distance, delta, delta * config.rpe_rel_tol)
        if len(pairs) == 0:
            continue
        trans, rot = relative_pose_errors(G, E, pairs)
        rpe.append(RpeResult(float(delta), len(pairs), ErrorStats.of(trans), ErrorStats.of(rot)))

    path = float(distance[-1])
    final = float(start_err[-1])
    return EvaluationResult(
        config=config, gt_frames=len(gt), est_poses=len(est), matched=len(assoc),
        coverage=len(assoc) / len(gt), gaps=find_gaps(assoc.gt_indices, gt.stamps_ns),
        path_length_m=path,
        duration_s=float(assoc.gt_matched.stamps_ns[-1] - assoc.gt_matched.stamps_ns[0]) * 1e-9,
        start_error_m=ErrorStats.of(start_err), final_error_m=final,
        drift_m_per_100m=100.0 * final / path if path > 0 else float('nan'),
        ate_m=ErrorStats.of(ate_err), alignment=align, rpe=tuple(rpe),
        stamps_ns=assoc.gt_matched.stamps_ns, distance_m=distance, gt_positions_m=gt_pos,
        est_anchored_m=est_anchored, est_aligned_m=est_aligned, start_errors_m=start_err,
        ate_errors_m=ate_err, gt_all_positions_m=gt.positions_m)
