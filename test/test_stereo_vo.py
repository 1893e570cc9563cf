"""The stereo VO core on a ray-cast corridor with exact ground truth, and its failure modes.

The scene (textured ground and two walls, sky beyond) is ray-cast per pixel in numpy: exact
geometry for a pinhole pair, cheap at 320x240, and independent of the simulator.  The VO on the
generated MuJoCo sequences is covered by test_e2e_slam.py.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.evaluation import evaluate, Trajectory
from vslam_weather_ros.frames import base_to_optical, matrix_to_quat, Pose
from vslam_weather_ros.vo.stereo_vo import (
    run_frames, StereoVO, StereoVoConfig, TrackStatus)

RIG = StereoRig.paper(320, 240)
_TEX = None


def _texture() -> np.ndarray:
    """Multi-scale seeded noise: corners at every scale, as on real asphalt and facades."""
    global _TEX
    if _TEX is None:
        rng = np.random.default_rng(7)
        tex = np.zeros((512, 512), np.float32)
        for cells, weight in ((8, 0.5), (32, 0.3), (128, 0.2)):
            small = rng.random((cells, cells)).astype(np.float32)
            tex += weight * cv2.resize(small, (512, 512), interpolation=cv2.INTER_CUBIC)
        _TEX = np.clip(40 + 180 * (tex - tex.min()) / (np.ptp(tex) + 1e-6), 0, 255)
    return _TEX


def render(T_map_base: np.ndarray, camera: str, *, fog_visibility_m: float | None = None,
           noise_seed: int = 0) -> np.ndarray:
    """RGB image of the corridor from one camera of the rig mounted on the car."""
    h, w = RIG.height, RIG.width
    T_map_cam = T_map_base @ base_to_optical(RIG.mount_ned(camera)).matrix()
    u, v = np.meshgrid(np.arange(w) + 0.0, np.arange(h) + 0.0)
    rays = np.stack([(u - RIG.cx) / RIG.fx, (v - RIG.cy) / RIG.fy, np.ones_like(u)], -1)
    dirs = rays @ T_map_cam[:3, :3].T
    origin = T_map_cam[:3, 3]
    best = np.full((h, w), np.inf)
    tu = np.zeros((h, w), np.float32)
    tv = np.zeros((h, w), np.float32)
    # (normal axis, plane offset, texture axes) for ground z=0 and walls y=+-7
    for axis, offset, (a, b) in ((2, 0.0, (0, 1)), (1, 7.0, (0, 2)), (1, -7.0, (0, 2))):
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (offset - origin[axis]) / dirs[..., axis]
            hit = (t > 0.1) & (t < best)
            p = origin + dirs * np.where(hit, t, 0.0)[..., None]
        best = np.where(hit, t, best)
        tu = np.where(hit, p[..., a] * 20.0, tu).astype(np.float32)
        tv = np.where(hit, p[..., b] * 20.0 + (100 if axis == 1 else 0), tv).astype(np.float32)
    img = cv2.remap(_texture(), tu % 512, tv % 512, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP)
    sky = ~np.isfinite(best)
    img[sky] = 200.0
    if fog_visibility_m is not None:
        dist = np.where(sky, 1e6, best * np.linalg.norm(rays, axis=-1))
        trans = np.exp(-2.996 / fog_visibility_m * dist)
        img = img * trans + 200.0 * (1 - trans)
    rng = np.random.default_rng(noise_seed)
    img = img + rng.normal(0, 2.0, img.shape)
    gray = np.clip(img, 0, 255).astype(np.uint8)
    return np.repeat(gray[..., None], 3, axis=2)


def corridor_drive(n: int = 60, step_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and car poses: forward along x with a slow S-curve in yaw and a small bump in z."""
    stamps = 5_000_000_000 + np.arange(n, dtype=np.int64) * 30_000_000
    T = np.tile(np.eye(4), (n, 1, 1))  # noqa: N806
    yaw, pos = 0.0, np.zeros(3)
    for i in range(n):
        yaw = 0.08 * np.sin(i / 15.0)
        if i:
            pos = pos + step_m * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        pos[2] = 0.05 * np.sin(i / 10.0)
        c, s = np.cos(yaw), np.sin(yaw)
        T[i, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[i, :3, 3] = pos
    return stamps, T


def run_corridor(n: int = 60, **render_kw: object) -> tuple[Trajectory, object]:
    stamps, T = corridor_drive(n)  # noqa: N806
    frames = ((int(s), render(t, 'left', noise_seed=2 * i, **render_kw),
               render(t, 'right', noise_seed=2 * i + 1, **render_kw))
              for i, (s, t) in enumerate(zip(stamps, T)))
    gt = Trajectory(stamps, T[:, :3, 3], matrix_to_quat(T[:, :3, :3]), source='corridor')
    return gt, run_frames(RIG, frames)


@pytest.fixture(scope='module')
def clear_run() -> tuple[Trajectory, object]:
    return run_corridor()


def test_clear_corridor_error_well_under_one_percent(clear_run: tuple) -> None:
    gt, run = clear_run
    res = evaluate(gt, run.trajectory())
    assert res.coverage == 1.0 and run.stats['lost'] == 0
    assert res.path_length_m > 15
    assert res.paper_error_m < 0.005 * res.path_length_m, res.summary()
    assert res.final_error_m < 0.01 * res.path_length_m
    # rotation follows the S-curve: RPE over 1 m well below a degree
    assert res.rpe[0].rotation_deg.mean < 0.3
    assert run.stats['keyframes'] >= 2  # the keyframe logic was exercised


def test_first_pose_is_the_map_origin(clear_run: tuple) -> None:
    _, run = clear_run
    first = run.results[0]
    assert first.status is TrackStatus.INITIALIZED
    np.testing.assert_allclose(first.T_map_base.position, 0.0, atol=1e-12)
    assert all(r.status in (TrackStatus.TRACKING, TrackStatus.KEYFRAME)
               for r in run.results[1:])


def test_deterministic(clear_run: tuple) -> None:
    gt, run = clear_run
    _, again = run_corridor()
    a, b = run.trajectory(), again.trajectory()
    np.testing.assert_array_equal(a.positions_m, b.positions_m)


def test_heavy_fog_is_measurably_worse(clear_run: tuple) -> None:
    gt, run = clear_run
    clear = evaluate(gt, run.trajectory())
    _, fog_run = run_corridor(fog_visibility_m=12.0)
    fog_traj = fog_run.trajectory()
    inliers_clear = run.stats['mean_inliers']
    assert fog_run.stats['mean_inliers'] < 0.7 * inliers_clear
    if len(fog_traj) >= 3:
        fog = evaluate(gt, fog_traj)
        assert fog.paper_error_m > 1.5 * clear.paper_error_m or fog.coverage < 1.0


def test_featureless_view_is_reported_lost_without_a_pose() -> None:
    stamps, T = corridor_drive(6)  # noqa: N806
    vo = StereoVO(RIG)
    results = []
    for i, (s, t) in enumerate(zip(stamps, T)):
        if i in (3, 4):
            blank = np.full((RIG.height, RIG.width, 3), 128, np.uint8)
            results.append(vo.process(int(s), blank, blank))
        else:
            results.append(vo.process(int(s), render(t, 'left'), render(t, 'right')))
    statuses = [r.status for r in results]
    assert statuses[3] is TrackStatus.LOST and statuses[4] is TrackStatus.LOST
    assert results[3].T_map_base is None and results[4].T_map_base is None
    assert statuses[5] is TrackStatus.INITIALIZED  # restarted, from the motion model
    assert vo.stats.lost == 2 and vo.stats.reinitializations == 1
    # the restart guess is near the truth (constant velocity over the gap)
    assert np.linalg.norm(results[5].T_map_base.position - T[5, :3, 3]) < 0.3


def test_config_validation_names_the_parameter() -> None:
    with pytest.raises(ParameterError, match='max_features'):
        StereoVoConfig(max_features=3)
    with pytest.raises(ParameterError, match="unknown stereo_vo parameter 'max_feature'"):
        StereoVoConfig.from_mapping({'max_feature': 100})
    with pytest.raises(ParameterError, match='must be an integer'):
        StereoVoConfig.from_mapping({'max_features': 10.5})
    assert StereoVoConfig.from_mapping({'max_features': 500.0}).max_features == 500
    vo = StereoVO(RIG)
    with pytest.raises(ParameterError, match='does not match the rig'):
        vo.process(0, np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10, 3), np.uint8))


def test_pose_convention_moving_forward_is_plus_x() -> None:
    stamps, T = corridor_drive(8)  # noqa: N806
    vo = StereoVO(RIG)
    last = None
    for s, t in zip(stamps, T):
        last = vo.process(int(s), render(t, 'left'), render(t, 'right'))
    assert isinstance(last.T_map_base, Pose)
    assert last.T_map_base.position[0] == pytest.approx(T[-1, 0, 3], abs=0.1)
    assert abs(last.T_map_base.position[2]) < 0.1


# ------------------------------------------------------------------------------ node adapter

def test_config_yaml_mirrors_the_defaults() -> None:
    from dataclasses import fields
    from pathlib import Path

    import yaml

    from vslam_weather_ros.nodes.stereo_vo import VoNodeConfig

    path = Path(__file__).resolve().parents[1] / 'config' / 'stereo_vo.yaml'
    params = yaml.safe_load(path.read_text())['stereo_vo']['ros__parameters']
    defaults = {f.name: f.default for cls in (VoNodeConfig, StereoVoConfig) for f in fields(cls)}
    assert params == defaults


def test_node_bad_parameters_are_one_line_exit_1(tmp_path, ros_env) -> None:
    import subprocess

    from test.helpers import installed_executable

    exe = str(installed_executable('stereo_vo'))
    existing = tmp_path / 'taken.txt'
    existing.write_text('# not ours\n')
    for args, message in (
            (['--ros-args', '-p', 'max_features:=3'], 'max_features=3'),
            (['--ros-args', '-p', 'qos:=sometimes'], 'sometimes'),
            (['--tum', str(existing)], 'refusing to overwrite'),
            (['--tum', str(existing / 'x.txt')], 'cannot write the trajectory')):
        res = subprocess.run([exe, *args], capture_output=True, text=True, env=ros_env,
                             timeout=60)
        assert res.returncode == 1, (args, res.stderr)
        assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert existing.read_text() == '# not ours\n'
    res = subprocess.run([exe, '--depth', 'many'], capture_output=True, text=True, env=ros_env,
                         timeout=60)
    assert res.returncode == 2 and '--depth' in res.stderr


def test_offline_cli_writes_the_same_trajectory_as_the_core(tmp_path) -> None:
    """``stereo_vo --path DIR --tum FILE``: the issue's offline mode, no DDS, same VO code."""
    from vslam_weather_ros.evaluation.trajectory import read_tum
    from vslam_weather_ros.formats.native import SequenceMeta, SequenceWriter
    from vslam_weather_ros.frames import base_flu_to_body_ned
    from vslam_weather_ros.nodes import stereo_vo as node
    from vslam_weather_ros.vo.stereo_vo import run_sequence

    stamps, T = corridor_drive(12)  # noqa: N806
    seq = tmp_path / 'corridor'
    with SequenceWriter(seq, meta=SequenceMeta(sequence_id='corridor', rig=RIG)) as writer:
        for i, (stamp, t) in enumerate(zip(stamps, T)):
            T_map_base = Pose(t[:3, 3], matrix_to_quat(t[:3, :3]))  # noqa: N806
            writer.write(int(stamp), render(t, 'left', noise_seed=2 * i),
                         render(t, 'right', noise_seed=2 * i + 1),
                         base_flu_to_body_ned(T_map_base))
    tum = tmp_path / 'vo.txt'
    assert node.main(['stereo_vo', '--path', str(seq), '--tum', str(tum)]) == 0
    est = read_tum(tum)
    core = run_sequence(str(seq)).trajectory()
    assert np.array_equal(est.stamps_ns, core.stamps_ns) and len(est) == 12
    assert np.allclose(est.positions_m, core.positions_m, atol=1e-8)
    gt = Trajectory(stamps, T[:, :3, 3], matrix_to_quat(T[:, :3, :3]))
    assert evaluate(gt, est).paper_error_m < 0.05  # 3.3 m of corridor
    before = tum.read_text()
    assert node.main(['stereo_vo', '--path', str(seq), '--tum', str(tum)]) == 1
    assert tum.read_text() == before
    assert node.main(['stereo_vo', '--path', str(tmp_path / 'none'),
                      '--tum', str(tmp_path / 'x.txt')]) == 1
    assert not list(tmp_path.glob('*x.txt*'))  # a failed run leaves no (partial) trajectory
