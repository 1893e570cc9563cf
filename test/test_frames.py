"""NED <-> REP-103 conversion: one module, tested by round trip and by known poses."""

from __future__ import annotations

import numpy as np

from vslam_weather_ros import frames
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.frames import Pose


def _random_pose(rng: np.random.Generator) -> Pose:
    return Pose(rng.normal(size=3) * 10, frames.quat_normalize(rng.normal(size=4)))


def test_quaternion_matrix_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = frames.quat_normalize(rng.normal(size=4))
        np.testing.assert_allclose(frames.matrix_to_quat(frames.quat_to_matrix(q)), q,
                                   atol=1e-12)


def test_ned_flu_round_trip() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        pose = _random_pose(rng)
        back = frames.base_flu_to_body_ned(frames.body_ned_to_base_flu(pose))
        np.testing.assert_allclose(back.matrix(), pose.matrix(), atol=1e-12)


def test_known_poses() -> None:
    # Car 10 m forward, 2 m right (east), 1 m up, heading 90 deg right (east) in NED.
    yaw = np.pi / 2
    ned = Pose(np.array([10.0, 2.0, -1.0]), np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]))
    flu = frames.body_ned_to_base_flu(ned)
    np.testing.assert_allclose(flu.position, [10.0, -2.0, 1.0])
    # FLU heading is -90 deg (to the right of x): base x axis points along map -y.
    np.testing.assert_allclose(flu.rotation[:, 0], [0.0, -1.0, 0.0], atol=1e-12)
    # The same physical point agrees: 1 m ahead of the car.
    ahead_ned = ned.position + ned.rotation @ [1, 0, 0]
    ahead_flu = flu.position + flu.rotation @ [1, 0, 0]
    np.testing.assert_allclose(frames.vec_ned_to_flu(ahead_ned), ahead_flu, atol=1e-12)


def test_camera_body_round_trip_and_optical_frame() -> None:
    rig = StereoRig()
    rng = np.random.default_rng(3)
    body = _random_pose(rng)
    cam = frames.body_to_camera(body, rig.mount_ned('left'))
    back = frames.camera_to_body(cam, rig.mount_ned('left'))
    np.testing.assert_allclose(back.matrix(), body.matrix(), atol=1e-12)
    opt = frames.base_to_optical(rig.mount_ned('right'))
    np.testing.assert_allclose(opt.position, [0.0, -0.26, 1.9])  # right camera is -y in FLU
    # Optical z (viewing direction) is base x; optical x (image right) is base -y.
    np.testing.assert_allclose(opt.rotation[:, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(opt.rotation[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(frames.R_FLU_OPTICAL, frames.quat_to_matrix(opt.quat_wxyz),
                               atol=1e-12)


def test_rig_intrinsics_match_the_paper() -> None:
    rig = StereoRig()
    assert rig.fovx_deg == 90.0
    assert abs(rig.fovy_deg - 73.7398) < 1e-3
    assert rig.P('right')[0, 3] == -208.0
    half = rig.scaled(400, 300)
    assert (half.fx, half.cx, half.cy, half.fovx_deg) == (200.0, 200.0, 150.0, 90.0)
