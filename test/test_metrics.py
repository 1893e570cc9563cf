"""The package's metrics against evo (the oracle; GPL-3, so only the tests import it).

Shared inputs: a 3-D ground-truth path with jittered 30 Hz stamps, and an estimate that is the
ground truth in another frame plus drift and noise, with tracking gaps and a time offset.
"""

from __future__ import annotations

import copy

from evo.core import metrics as evo_metrics
from evo.core import sync as evo_sync
from evo.core.trajectory import PoseTrajectory3D
import numpy as np
import pytest

from vslam_weather_ros.errors import EvaluationError
from vslam_weather_ros.evaluation import associate, evaluate, EvaluationConfig, Trajectory
from vslam_weather_ros.evaluation.metrics import rotation_angle_deg, umeyama
from vslam_weather_ros.frames import matrix_to_quat, quat_to_matrix

TOL = 1e-6


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_gt(n: int = 400, seed: int = 1) -> Trajectory:
    """A car-like path: curving in the plane, rolling hills in z, heading along the tangent."""
    rng = np.random.default_rng(seed)
    stamps = 1_000_000_000 + np.arange(n, dtype=np.int64) * 30_000_000
    stamps += rng.integers(-200_000, 200_000, n)
    t = np.arange(n) * 0.03
    yaw = 0.35 * np.sin(0.4 * t) + 0.1 * t
    speed = 8.0
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * speed * 0.03, axis=0)
    z = 1.5 * np.sin(0.25 * t)
    pos = np.column_stack([xy, z])
    quats = matrix_to_quat(np.stack([_rot_z(a) for a in yaw]))
    return Trajectory(stamps, pos, quats, source='gt')


def make_est(gt: Trajectory, *, offset_ns: int = 0, drop: tuple[slice, ...] = (),
             seed: int = 2, scale: float = 1.0) -> Trajectory:
    """Ground truth seen from another origin, with a yaw drift, noise, gaps and shifted stamps."""
    rng = np.random.default_rng(seed)
    T = gt.matrices()  # noqa: N806
    n = len(gt)
    frame = np.eye(4)
    tilt = np.array([0.99, 0.05, -0.03, 0.0])
    frame[:3, :3] = _rot_z(0.7) @ quat_to_matrix(tilt / np.linalg.norm(tilt))
    frame[:3, 3] = [5.0, -3.0, 0.4]
    out = np.empty_like(T)
    for i in range(n):
        drift = np.eye(4)
        drift[:3, :3] = _rot_z(0.0004 * i)
        drift[:3, 3] = 0.002 * i * np.array([1.0, 0.5, -0.2]) + rng.normal(0, 0.05, 3)
        noisy = T[i] @ drift
        noisy[:3, 3] *= scale
        out[i] = frame @ noisy
    keep = np.ones(n, dtype=bool)
    for s in drop:
        keep[s] = False
    stamps = gt.stamps_ns[keep] - offset_ns + rng.integers(-1_000_000, 1_000_000, keep.sum())
    return Trajectory.from_matrices(stamps, out[keep], source='est')


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(positions_xyz=traj.positions_m.copy(),
                            orientations_quat_wxyz=traj.quats_wxyz.copy(),
                            timestamps=traj.stamps_ns.astype(float) * 1e-9)


CASES = {
    'aligned_no_gaps': dict(offset_ns=0, drop=()),
    'gaps': dict(offset_ns=0, drop=(slice(0, 12), slice(100, 160), slice(390, 400))),
    'offset_and_gaps': dict(offset_ns=250_000_000, drop=(slice(50, 90),)),
}


@pytest.fixture(params=sorted(CASES))
def pair(request: pytest.FixtureRequest) -> tuple[Trajectory, Trajectory, int]:
    gt = make_gt()
    case = CASES[request.param]
    return gt, make_est(gt, **case), case['offset_ns']


def _evo_synced(gt: Trajectory, est: Trajectory,
                offset_ns: int) -> tuple[PoseTrajectory3D, PoseTrajectory3D]:
    return evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01,
                                           offset_2=offset_ns * 1e-9)


def test_association_matches_evo(pair: tuple[Trajectory, Trajectory, int]) -> None:
    gt, est, offset_ns = pair
    ours = associate(gt, est, tolerance_ns=10_000_000, offset_ns=offset_ns)
    idx_gt, idx_est = evo_sync.matching_time_indices(
        gt.stamps_ns * 1e-9, est.stamps_ns * 1e-9, max_diff=0.01, offset_2=offset_ns * 1e-9)
    assert ours.gt_indices.tolist() == idx_gt
    assert ours.est_indices.tolist() == idx_est
    assert len(ours) < len(gt) or offset_ns == 0


def test_paper_metric_matches_evo_ape_with_origin_alignment(
        pair: tuple[Trajectory, Trajectory, int]) -> None:
    gt, est, offset_ns = pair
    ref, e = _evo_synced(gt, est, offset_ns)
    e.align_origin(ref)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    res = evaluate(gt, est, EvaluationConfig(offset_ns=offset_ns))
    stats = ape.get_all_statistics()
    assert res.paper_error_m == pytest.approx(stats['mean'], abs=TOL)
    assert res.start_error_m.rmse == pytest.approx(stats['rmse'], abs=TOL)
    assert res.start_error_m.max == pytest.approx(stats['max'], abs=TOL)
    np.testing.assert_allclose(res.start_errors_m, ape.error, atol=TOL)
    assert res.paper_error_m > 0.1  # the estimate drifts: the metric is not trivially zero


@pytest.mark.parametrize('correct_scale', [False, True])
def test_ate_matches_evo_umeyama(pair: tuple[Trajectory, Trajectory, int],
                                 correct_scale: bool) -> None:
    gt, est, offset_ns = pair
    if correct_scale:
        est = make_est(gt, offset_ns=offset_ns, scale=1.07,
                       drop=CASES['gaps']['drop'] if offset_ns == 0 else ())
    ref, e = _evo_synced(gt, est, offset_ns)
    rot, trans, scale = e.align(ref, correct_scale=correct_scale)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    stats = ape.get_all_statistics()
    res = evaluate(gt, est, EvaluationConfig(offset_ns=offset_ns, correct_scale=correct_scale))
    for key in ('rmse', 'mean', 'median', 'max', 'min', 'std'):
        assert getattr(res.ate_m, key) == pytest.approx(stats[key], abs=TOL), key
    np.testing.assert_allclose(res.alignment.rotation, rot, atol=TOL)
    np.testing.assert_allclose(res.alignment.translation, trans, atol=TOL)
    assert res.alignment.scale == pytest.approx(scale, abs=TOL)
    if correct_scale:
        assert res.alignment.scale == pytest.approx(1 / 1.07, abs=0.01)


@pytest.mark.parametrize('delta_m', [1.0, 10.0, 50.0])
def test_rpe_matches_evo(pair: tuple[Trajectory, Trajectory, int], delta_m: float) -> None:
    gt, est, offset_ns = pair
    ref, e = _evo_synced(gt, est, offset_ns)
    res = evaluate(gt, est, EvaluationConfig(offset_ns=offset_ns, rpe_deltas_m=(delta_m,)))
    (rpe,) = res.rpe
    for relation, ours in ((evo_metrics.PoseRelation.translation_part, rpe.translation_m),
                           (evo_metrics.PoseRelation.rotation_angle_deg, rpe.rotation_deg)):
        metric = evo_metrics.RPE(relation, delta=delta_m, delta_unit=evo_metrics.Unit.meters,
                                 rel_delta_tol=0.1, all_pairs=True, pairs_from_reference=True)
        metric.process_data((copy.deepcopy(ref), copy.deepcopy(e)))
        stats = metric.get_all_statistics()
        assert rpe.pairs == len(metric.error)
        for key in ('rmse', 'mean', 'median', 'max'):
            assert getattr(ours, key) == pytest.approx(stats[key], abs=TOL), (relation, key)


def test_coverage_and_gaps_name_where_tracking_was_lost() -> None:
    gt = make_gt()
    est = make_est(gt, drop=(slice(0, 12), slice(100, 160), slice(390, 400)))
    res = evaluate(gt, est)
    assert res.matched == 400 - 12 - 60 - 10
    assert res.coverage == pytest.approx(res.matched / 400)
    assert [(g.first_index, g.end_index) for g in res.gaps] == [(0, 12), (100, 160), (390, 400)]
    assert res.gaps[1].start_ns == gt.stamps_ns[100] and res.gaps[1].end_ns == gt.stamps_ns[160]
    assert res.summary()['tracking_lost'] is True
    full = evaluate(gt, make_est(gt))
    assert full.coverage == 1.0 and full.gaps == ()


def test_perfect_estimate_in_another_frame_scores_zero() -> None:
    gt = make_gt(120)
    T = gt.matrices()  # noqa: N806
    frame = np.eye(4)
    frame[:3, :3] = _rot_z(1.2)
    frame[:3, 3] = [10.0, 2.0, -1.0]
    est = Trajectory.from_matrices(gt.stamps_ns, frame @ T)
    res = evaluate(gt, est)
    assert res.paper_error_m < 1e-9 and res.ate_m.max < 1e-9 and res.final_error_m < 1e-9
    assert all(r.translation_m.max < 1e-9 and r.rotation_deg.max < 1e-6 for r in res.rpe)
    # ...while a pure 2 % scale error shows up as drift in the paper metric and in RPE.
    scaled = T.copy()
    scaled[:, :3, 3] *= 1.02
    res2 = evaluate(gt, Trajectory.from_matrices(gt.stamps_ns, scaled))
    assert res2.drift_m_per_100m == pytest.approx(2.0, rel=0.05)


def test_drift_per_100m_is_final_error_over_path() -> None:
    gt = make_gt()
    res = evaluate(gt, make_est(gt))
    assert res.drift_m_per_100m == pytest.approx(100 * res.final_error_m / res.path_length_m)
    assert res.path_length_m == pytest.approx(gt.path_length_m)


def test_rotation_angle_is_accurate_near_zero_and_pi() -> None:
    for angle in (1e-9, 1e-4, 0.5, np.pi - 1e-7):
        assert rotation_angle_deg(_rot_z(angle)) == pytest.approx(np.degrees(angle), rel=1e-6)


def test_umeyama_recovers_a_known_similarity() -> None:
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    rot = _rot_z(0.3) @ quat_to_matrix(np.array([0.9, 0.3, 0.1, 0.0]) / np.linalg.norm(
        [0.9, 0.3, 0.1, 0.0]))
    dst = 2.5 * src @ rot.T + [1.0, 2.0, 3.0]
    al = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(al.rotation, rot, atol=1e-9)
    assert al.scale == pytest.approx(2.5)


def test_nothing_to_compare_is_one_clear_error() -> None:
    gt = make_gt(50)
    far = Trajectory(gt.stamps_ns + 10_000_000_000, gt.positions_m, gt.quats_wxyz)
    with pytest.raises(EvaluationError, match='no estimated pose within 10 ms'):
        evaluate(gt, far)
    with pytest.raises(EvaluationError, match='need at least 3'):
        evaluate(gt, gt.subset([0, 1]))
    with pytest.raises(EvaluationError, match='strictly increase'):
        Trajectory(np.array([2, 1]), np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(EvaluationError, match='RPE distances'):
        EvaluationConfig(rpe_deltas_m=(0.0,))
