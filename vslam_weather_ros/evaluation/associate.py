"""Pair ground-truth and estimated poses by timestamp.

Each ground-truth pose takes the estimate nearest in time (after adding ``offset_ns`` to the
estimate's stamps) if it lies within ``tolerance_ns``; ties go to the earlier estimate.  An
estimate is used at most once (the closest ground-truth pose keeps it), so a sparse estimate
cannot be counted several times and inflate coverage.  With a tolerance below half the frame
period (the default, 10 ms at 30 Hz) this is exactly TUM's/evo's nearest-stamp matching.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vslam_weather_ros.errors import EvaluationError
from vslam_weather_ros.evaluation.trajectory import Trajectory

DEFAULT_TOLERANCE_NS = 10_000_000


@dataclass(frozen=True)
class Association:
    """Matched index pairs into ``gt`` and ``est`` (both increasing) plus the sources."""

    gt: Trajectory
    est: Trajectory
    gt_indices: np.ndarray
    est_indices: np.ndarray
    offset_ns: int
    tolerance_ns: int

    def __len__(self) -> int:
        return len(self.gt_indices)

    @property
    def gt_matched(self) -> Trajectory:
        return self.gt.subset(self.gt_indices)

    @property
    def est_matched(self) -> Trajectory:
        return self.est.subset(self.est_indices)


def associate(gt: Trajectory, est: Trajectory, *, tolerance_ns: int = DEFAULT_TOLERANCE_NS,
              offset_ns: int = 0) -> Association:
    """Nearest-stamp association (see module doc). Raises if nothing matches."""
    if tolerance_ns < 0:
        raise EvaluationError(f'association tolerance {tolerance_ns} ns must be >= 0')
    if len(gt) == 0 or len(est) == 0:
        raise EvaluationError('cannot associate an empty trajectory')
    est_stamps = est.stamps_ns + np.int64(offset_ns)
    right = np.searchsorted(est_stamps, gt.stamps_ns, side='left')
    right_c = np.clip(right, 0, len(est_stamps) - 1)
    left_c = np.clip(right - 1, 0, len(est_stamps) - 1)
    d_right = np.abs(est_stamps[right_c] - gt.stamps_ns)
    d_left = np.abs(gt.stamps_ns - est_stamps[left_c])
    take_left = d_left <= d_right
    nearest = np.where(take_left, left_c, right_c)
    diff = np.where(take_left, d_left, d_right)
    ok = diff <= tolerance_ns
    gt_idx = np.nonzero(ok)[0]
    est_idx = nearest[ok]
    diff = diff[ok]
    if len(est_idx) > 1:
        # One estimate per ground-truth pose: among repeats keep the closest (first on ties).
        order = np.lexsort((gt_idx, diff, est_idx))
        first = np.ones(len(order), dtype=bool)
        first[1:] = est_idx[order][1:] != est_idx[order][:-1]
        keep = np.sort(order[first])
        gt_idx, est_idx = gt_idx[keep], est_idx[keep]
    if len(gt_idx) == 0:
        raise EvaluationError(
            f'no estimated pose within {tolerance_ns / 1e6:g} ms of a ground-truth stamp '
            f'(ground truth {gt.stamps_ns[0]}..{gt.stamps_ns[-1]} ns, estimate '
            f'{est_stamps[0]}..{est_stamps[-1]} ns after offset {offset_ns} ns); '
            f'check --offset / --tolerance or whether the estimate is restamped')
    return Association(gt, est, gt_idx.astype(np.int64), est_idx.astype(np.int64),
                       int(offset_ns), int(tolerance_ns))
