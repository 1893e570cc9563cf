"""``evaluate`` end to end on real files: a native sequence, TUM/CSV files and bags written by
independent writers (rosbags' MCAP writer), plus each bad input's one-line error and exit code."""

from __future__ import annotations

import json
from pathlib import Path
import shutil
import subprocess
from test.helpers import installed_executable
from test.test_metrics import make_est, make_gt

import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.cli import evaluate as cli
from vslam_weather_ros.evaluation import evaluate, load_trajectory, Trajectory
from vslam_weather_ros.evaluation.trajectory import read_csv, read_tum, write_csv, write_tum
from vslam_weather_ros.formats.native import SequenceMeta, SequenceWriter
from vslam_weather_ros.frames import base_flu_to_body_ned, Pose


def write_native_gt(path: Path, gt: Trajectory) -> Path:
    """A tiny native sequence (32x24 grey images) whose car poses are ``gt`` (FLU -> NED)."""
    rig = StereoRig.paper(32, 24)
    img = np.full((24, 32, 3), 90, np.uint8)
    with SequenceWriter(path, meta=SequenceMeta(sequence_id=path.name, world='urban', rig=rig),
                        workers=1) as writer:
        for stamp, pos, quat in zip(gt.stamps_ns, gt.positions_m, gt.quats_wxyz):
            writer.write(int(stamp), img, img, base_flu_to_body_ned(Pose(pos, quat)))
    return path


def write_bag(path: Path, traj: Trajectory, *, topic: str = '/vo/odom',
              msgtype: str = 'nav_msgs/msg/Odometry', extra_topic: str | None = None) -> Path:
    """A rosbag2 MCAP bag written by rosbags (not by our code), stamps in the headers."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = [writer.add_connection(topic, msgtype, typestore=ts)]
        if extra_topic:
            conns.append(writer.add_connection(extra_topic, msgtype, typestore=ts))
        for stamp, p, q in zip(traj.stamps_ns, traj.positions_m, traj.quats_wxyz):
            header = t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=int(stamp) // 10**9,
                                                       nanosec=int(stamp) % 10**9),
                frame_id='map')
            pose = t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=p[0], y=p[1], z=p[2]),
                orientation=t['geometry_msgs/msg/Quaternion'](x=q[1], y=q[2], z=q[3], w=q[0]))
            if msgtype == 'nav_msgs/msg/Odometry':
                twist = t['geometry_msgs/msg/Twist'](
                    linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0))
                msg = t[msgtype](
                    header=header, child_frame_id='base_link',
                    pose=t['geometry_msgs/msg/PoseWithCovariance'](
                        pose=pose, covariance=np.zeros(36)),
                    twist=t['geometry_msgs/msg/TwistWithCovariance'](
                        twist=twist, covariance=np.zeros(36)))
            else:
                msg = t[msgtype](header=header, pose=pose)
            data = ts.serialize_cdr(msg, msgtype)
            for conn in conns:
                # Receive time later than the header stamp: the reader must use the header.
                writer.write(conn, int(stamp) + 7_000_000, data)
    return path


@pytest.fixture(scope='module')
def shared(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    root = tmp_path_factory.mktemp('eval')
    gt = make_gt(150)
    est = make_est(gt, drop=(slice(40, 60),))
    return {'root': root, 'gt': gt, 'est': est,
            'native': write_native_gt(root / 'urban_default', gt)}


def test_native_ground_truth_reads_back_as_flu_car_pose(shared: dict) -> None:
    back = load_trajectory(shared['native'])
    gt: Trajectory = shared['gt']
    np.testing.assert_array_equal(back.stamps_ns, gt.stamps_ns)
    np.testing.assert_allclose(back.positions_m, gt.positions_m, atol=1e-12)
    np.testing.assert_allclose(back.quats_wxyz, gt.quats_wxyz, atol=1e-12)


def test_tum_and_csv_round_trip_exactly(shared: dict, tmp_path: Path) -> None:
    est: Trajectory = shared['est']
    tum = read_tum(write_tum(tmp_path / 'est.txt', est))
    csv = read_csv(write_csv(tmp_path / 'est.csv', est))
    for back in (tum, csv):
        np.testing.assert_array_equal(back.stamps_ns, est.stamps_ns)
        np.testing.assert_allclose(back.positions_m, est.positions_m, atol=1e-8)
        np.testing.assert_allclose(back.quats_wxyz, est.quats_wxyz, atol=1e-8)


def test_tolerant_csv_header_euroc_style(tmp_path: Path) -> None:
    path = tmp_path / 'euroc.csv'
    path.write_text('#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], '
                    'q_RS_x [], q_RS_y [], q_RS_z []\r\n'
                    '1403636579763555584,1,2,3,1,0,0,0\r\n'
                    '1403636579813555456,1.5,2,3,1,0,0,0\r\n')
    traj = read_csv(path)
    assert traj.stamps_ns.tolist() == [1403636579763555584, 1403636579813555456]
    assert traj.positions_m[1].tolist() == [1.5, 2.0, 3.0]


def test_bag_odometry_and_bare_mcap_give_the_same_numbers(shared: dict, tmp_path: Path) -> None:
    est: Trajectory = shared['est']
    bag = write_bag(tmp_path / 'est_bag', est)
    from_bag = load_trajectory(bag, topic='/vo/odom')
    np.testing.assert_array_equal(from_bag.stamps_ns, est.stamps_ns)
    np.testing.assert_allclose(from_bag.positions_m, est.positions_m, atol=1e-12)
    bare = tmp_path / 'bare.mcap'
    shutil.copy(next(bag.glob('*.mcap')), bare)
    from_mcap = load_trajectory(bare)
    np.testing.assert_array_equal(from_mcap.stamps_ns, est.stamps_ns)
    np.testing.assert_allclose(from_mcap.quats_wxyz, est.quats_wxyz, atol=1e-12)
    posed = load_trajectory(write_bag(tmp_path / 'pose_bag', est, topic='/slam/pose',
                                      msgtype='geometry_msgs/msg/PoseStamped'))
    gt = shared['gt']
    assert evaluate(gt, posed).paper_error_m == pytest.approx(evaluate(gt, est).paper_error_m)


def test_cli_writes_report_files(shared: dict, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    est_file = write_tum(tmp_path / 'est.txt', shared['est'])
    out = tmp_path / 'report'
    code = cli.main(['--gt', str(shared['native']), '--est', str(est_file), '--out', str(out),
                     '--ros-args', '-r', '__node:=evaluate'])
    assert code == 0
    text = capsys.readouterr().out
    assert 'paper metric' in text and 'coverage' in text
    data = json.loads((out / 'metrics.json').read_text())
    expected = evaluate(shared['gt'], shared['est'])
    assert data['paper_mean_error_m'] == pytest.approx(expected.paper_error_m, abs=1e-6)
    assert data['matched'] == 130 and data['gaps'][0]['first_index'] == 40
    rows = (out / 'per_frame.csv').read_text().splitlines()
    assert len(rows) == 1 + 130
    for name in ('top_view.png', 'error_over_distance.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_metrics_json_is_strict_json_when_a_metric_is_undefined(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A car that never moves: drift per 100 m is undefined -> null, not Python's NaN token."""
    stamps = 1_000_000_000 + 33_333_333 * np.arange(10, dtype=np.int64)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (10, 1))
    still = Trajectory(stamps, np.zeros((10, 3)), quats)
    moving = Trajectory(stamps, np.outer(np.arange(10) * 0.01, [1.0, 0.0, 0.0]), quats)
    out = tmp_path / 'report'
    code = cli.main(['--gt', str(write_tum(tmp_path / 'gt.txt', still)), '--est',
                     str(write_tum(tmp_path / 'est.txt', moving)), '--out', str(out),
                     '--no-plots'])
    assert code == 0
    assert 'no drift rate (no ground-truth path)' in capsys.readouterr().out

    def reject(token: str) -> None:
        raise AssertionError(f'metrics.json holds {token}, which is not JSON')

    data = json.loads((out / 'metrics.json').read_text(), parse_constant=reject)
    assert data['drift_m_per_100m'] is None
    assert data['final_error_m'] == pytest.approx(0.09)


def test_cli_resolves_sequence_id_under_data_root(shared: dict, tmp_path: Path) -> None:
    est_file = write_tum(tmp_path / 'est.txt', shared['est'])
    assert cli.main(['--gt', 'urban_default', '--data-root', str(shared['root']),
                     '--est', str(est_file)]) == 0


def test_installed_executable_and_bad_inputs(shared: dict, tmp_path: Path,
                                             ros_env: dict[str, str]) -> None:
    exe = str(installed_executable('evaluate'))
    bag = write_bag(tmp_path / 'two', shared['est'], extra_topic='/other/odom')
    ok = subprocess.run([exe, '--gt', str(shared['native']), '--est', str(bag), '--topic',
                         '/vo/odom'], capture_output=True, text=True, env=ros_env, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert 'paper metric' in ok.stdout

    def fails(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([exe, *args], capture_output=True, text=True, env=ros_env,
                              timeout=120)

    cases = [
        (('--gt', str(shared['native']), '--est', str(tmp_path / 'missing.txt')), 1,
         'missing.txt: no such file'),
        (('--gt', str(shared['native']), '--est', str(bag)), 1, 'choose one with --topic'),
        (('--gt', str(shared['native']), '--est', str(bag), '--topic', '/nope'), 1,
         "no Odometry/PoseStamped topic '/nope'"),
        (('--gt', 'urban_fog_100', '--data-root', str(tmp_path), '--est', str(bag)), 1,
         "sequence 'urban_fog_100' not found"),
        (('--gt', str(shared['native']), '--est', str(bag), '--rpe-deltas', 'ten'), 2,
         '--rpe-deltas'),
        (('--est', str(bag),), 2, '--gt'),
    ]
    bad_tum = tmp_path / 'bad.txt'
    bad_tum.write_text('0.0 1 2 3 0 0 0 1\n0.03 1 2 3 0 0\n')
    cases.append((('--gt', str(shared['native']), '--est', str(bad_tum)), 1,
                  'bad.txt:2: expected'))
    for args, code, message in cases:
        res = fails(*args)
        assert res.returncode == code, (args, res.stderr)
        assert message in res.stderr, (args, res.stderr)
        if code == 1:
            assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_ground_truth_from_a_recorded_bag(shared: dict, tmp_path: Path) -> None:
    """``--gt`` may be a bag of the player's /ground_truth/odom (what the recorder writes)."""
    gt_bag = write_bag(tmp_path / 'gt_bag', shared['gt'], topic='/ground_truth/odom')
    est_bag = write_bag(tmp_path / 'est_bag', shared['est'])
    out = tmp_path / 'r'
    assert cli.main(['--gt', str(gt_bag), '--est', str(est_bag), '--out', str(out),
                     '--no-plots']) == 0
    data = json.loads((out / 'metrics.json').read_text())
    expected = evaluate(shared['gt'], shared['est'])
    assert data['paper_mean_error_m'] == pytest.approx(expected.paper_error_m, abs=1e-9)
    assert not (out / 'top_view.png').exists()


def test_ci_gate_exit_code_names_the_failing_metric(shared: dict, tmp_path: Path) -> None:
    """``--fail-above``/``--min-coverage``: 0 within the limits, 1 + one line naming the rest."""
    est_file = write_tum(tmp_path / 'est.txt', shared['est'])
    result = evaluate(shared['gt'], shared['est'])
    base = [str(installed_executable('evaluate')), '--gt', str(shared['native']), '--est',
            str(est_file)]

    def run(*gate: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*base, *gate], capture_output=True, text=True, timeout=120)

    mean, ate = result.paper_error_m, result.ate_m.rmse
    ok = run('--fail-above', f'mean={mean * 1.01 + 1e-9:.9f},ate_rmse={ate * 1.01 + 1e-9:.9f}',
             '--min-coverage', f'{result.coverage - 0.01:.4f}')
    assert ok.returncode == 0, ok.stderr
    assert 'evaluate: gate passed: mean' in ok.stdout and 'coverage' in ok.stdout
    too_strict = run('--fail-above', f'mean=10,ate_rmse={ate * 0.5:.9f}')
    assert too_strict.returncode == 1, too_strict.stderr
    (line,) = too_strict.stderr.strip().splitlines()
    assert line.startswith('evaluate: gate failed: ate_rmse ') and 'mean' not in line
    assert f'> {ate * 0.5:.4g} m' in line
    coverage = run('--min-coverage', '0.95')  # 20 of 150 frames have no pose
    assert coverage.returncode == 1
    assert f'coverage {result.coverage:.4g} < 0.95' in coverage.stderr
    for bad, message in (('mean=two', "'two' is not a number"), ('speed=1', 'unknown metric'),
                         ('mean', 'expected METRIC=LIMIT'), ('mean=1,mean=2', 'given twice'),
                         ('mean=-1', '>= 0')):
        res = run('--fail-above', bad)
        assert res.returncode == 2 and message in res.stderr, (bad, res.stderr)
    res = run('--min-coverage', '90')
    assert res.returncode == 2 and '--min-coverage' in res.stderr


def write_tf_bag(path: Path, est: Trajectory, gt: Trajectory) -> Path:
    """A rosbags-written bag whose /tf carries the ground truth ``map`` -> ``base_link`` (as the
    player's) and, in the same messages, a SLAM node's ``/map`` -> ``camera_link`` (a leading
    slash, as ROS 1 bags write it): the estimate is the second transform only."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types

    def transform(stamp: int, parent: str, child: str, p: np.ndarray, q: np.ndarray) -> object:
        return t['geometry_msgs/msg/TransformStamped'](
            header=t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=stamp // 10**9,
                                                       nanosec=stamp % 10**9),
                frame_id=parent),
            child_frame_id=child,
            transform=t['geometry_msgs/msg/Transform'](
                translation=t['geometry_msgs/msg/Vector3'](x=p[0], y=p[1], z=p[2]),
                rotation=t['geometry_msgs/msg/Quaternion'](x=q[1], y=q[2], z=q[3], w=q[0])))

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=ts)
        for i, (stamp, p, q) in enumerate(zip(est.stamps_ns, est.positions_m, est.quats_wxyz)):
            stamp = int(stamp)
            msg = t['tf2_msgs/msg/TFMessage'](transforms=[
                transform(stamp, 'map', 'base_link', gt.positions_m[i], gt.quats_wxyz[i]),
                transform(stamp, '/map', 'camera_link', p, q)])
            writer.write(conn, stamp + 7_000_000, ts.serialize_cdr(msg, 'tf2_msgs/msg/TFMessage'))
    return path


def test_estimate_from_one_transform_of_tf(shared: dict, tmp_path: Path,
                                           ros_env: dict[str, str]) -> None:
    """``--tf map:camera_link``: a SLAM node that publishes its pose only on /tf."""
    est: Trajectory = shared['est']
    bag = write_tf_bag(tmp_path / 'tf_bag', est, shared['gt'])
    for source in (bag, next(bag.glob('*.mcap'))):  # the rosbag2 folder and the bare file
        got = load_trajectory(source, tf_frames=('map', 'camera_link'))
        np.testing.assert_array_equal(got.stamps_ns, est.stamps_ns)
        np.testing.assert_allclose(got.positions_m, est.positions_m, atol=1e-12)
        np.testing.assert_allclose(got.quats_wxyz, est.quats_wxyz, atol=1e-12)
        assert (got.frame_id, got.child_frame_id) == ('map', 'camera_link')
    exe = str(installed_executable('evaluate'))

    def evaluate_cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([exe, '--gt', str(shared['native']), '--est', *args],
                              capture_output=True, text=True, env=ros_env, timeout=120)

    ok = evaluate_cli(str(bag), '--tf', 'map:camera_link', '--no-plots')
    assert ok.returncode == 0, ok.stderr
    expected = evaluate(shared['gt'], est).paper_error_m
    assert f'{expected:.3f}' in ok.stdout, (expected, ok.stdout)
    tum = write_tum(tmp_path / 'est.txt', est)
    for args, message in (
            ((str(bag), '--tf', 'map:nope'),
             'no transform map:nope; transforms there: map:base_link, map:camera_link'),
            ((str(bag), '--tf', 'camera_link'), 'expected PARENT:CHILD'),
            ((str(bag), '--tf', 'map:camera_link', '--topic', '/tf_static'),
             "no TFMessage topic '/tf_static'"),
            ((str(tum), '--tf', 'map:camera_link'), '--topic and --tf only apply to bags')):
        res = evaluate_cli(*args)
        assert res.returncode == 1, (args, res.stderr)
        assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1, \
            (args, res.stderr)
