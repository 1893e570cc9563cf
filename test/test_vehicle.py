"""The physics car: rests on four wheels, drives, steers right for +1, brakes, carries the rig."""

from __future__ import annotations

import math
from test.helpers import flat_world, hills_world

import mujoco
import numpy as np
import pytest
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import quat_to_matrix
from vslam_weather_ros.sim.vehicle import add_car, CAMERA_NAMES, CarParams

DT_S = 1.0 / 480.0


def _car(world=flat_world, rig: StereoRig | None = None, params: CarParams | None = None):
    ground = world('urban')
    spec = ground.spec
    spec.option.timestep = DT_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    handles = add_car(spec, rig or StereoRig(), ground_z=ground.ground_height(0.0, 0.0),
                      params=params)
    model = spec.compile()
    data = mujoco.MjData(model)
    return model, data, handles.bind(model), handles


def _drive(model, data, control, seconds: float, throttle: float, steering: float = 0.0,
           handbrake: bool = False) -> None:
    for _ in range(int(round(seconds / DT_S))):
        control.apply(data, throttle, steering, handbrake)
        mujoco.mj_step(model, data)


def _tyre_contacts(model, data) -> int:
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, data.contact.geom[i, k])
             for i in range(data.ncon) for k in (0, 1)}
    return sum(1 for n in names if n and n.endswith('_tyre'))


def test_car_rests_on_four_wheels_at_ground_level() -> None:
    model, data, control, _ = _car()
    _drive(model, data, control, 1.0, 0.0, handbrake=True)
    assert _tyre_contacts(model, data) == 4
    assert abs(data.xpos[control.body_id][2]) < 0.02  # preloaded suspension: origin on ground
    assert control.speed_mps(data) < 0.02
    total = model.body_subtreemass[control.body_id]
    assert total == pytest.approx(CarParams().total_mass_kg + 4 * 1.0 + 2 * 1.0, rel=1e-6)


def test_throttle_gives_the_designed_steady_speed_and_handbrake_stops() -> None:
    model, data, control, handles = _car()
    _drive(model, data, control, 15.0, 0.7)
    expected = handles.params.steady_speed_mps(0.7)
    assert control.speed_mps(data) == pytest.approx(expected, rel=0.1)
    assert abs(data.xpos[control.body_id][1]) < 0.05  # straight: no lateral drift
    _drive(model, data, control, 3.0, 0.0, handbrake=True)
    assert control.speed_mps(data) < 0.05


@pytest.mark.parametrize('steering, sign', [(0.5, -1.0), (-0.5, 1.0)])
def test_positive_steering_turns_right(steering: float, sign: float) -> None:
    """AirSim's convention: +1 is full right, i.e. clockwise seen from above (FLU yaw < 0)."""
    model, data, control, _ = _car()
    _drive(model, data, control, 3.0, 0.5)
    _drive(model, data, control, 2.0, 0.5, steering)
    rot = data.xmat[control.body_id].reshape(3, 3)
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    assert sign * yaw > 0.3
    assert sign * data.xpos[control.body_id][1] > 0.5


def test_cameras_sit_on_the_rig_mount_and_look_forward() -> None:
    rig = StereoRig.paper(320, 240)
    model, data, control, _ = _car(rig=rig)
    mujoco.mj_forward(model, data)
    body_rot = data.xmat[control.body_id].reshape(3, 3)
    for cam, y_flu in (('left', 0.26), ('right', -0.26)):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES[cam])
        assert model.cam_bodyid[cid] == control.body_id
        np.testing.assert_allclose(model.cam_pos[cid], [0.0, y_flu, 1.9], atol=1e-9)
        assert model.cam_fovy[cid] == pytest.approx(rig.fovy_deg)
        cam_rot = body_rot.T @ data.cam_xmat[cid].reshape(3, 3)
        np.testing.assert_allclose(cam_rot[:, 2], [-1.0, 0.0, 0.0], atol=1e-9)  # looks along +x
        np.testing.assert_allclose(cam_rot[:, 1], [0.0, 0.0, 1.0], atol=1e-9)  # image up = up
    left = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES['left'])
    right = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES['right'])
    baseline = np.linalg.norm(data.cam_xpos[left] - data.cam_xpos[right])
    assert baseline == pytest.approx(rig.baseline_m)
    assert quat_to_matrix(model.cam_quat[left]).shape == (3, 3)


def test_car_drives_over_a_heightfield_on_all_wheels() -> None:
    model, data, control, _ = _car(hills_world)
    _drive(model, data, control, 1.0, 0.0, handbrake=True)
    z0 = data.xpos[control.body_id][2]
    contacts = []
    for _ in range(20):
        _drive(model, data, control, 0.5, 0.7)
        contacts.append(_tyre_contacts(model, data))
    assert data.xpos[control.body_id][0] > 25.0
    assert abs(data.xpos[control.body_id][2] - z0) > 1.0  # it really went up or down hill
    assert np.mean(np.array(contacts) == 4) >= 0.9
    up = data.xmat[control.body_id].reshape(3, 3)[:, 2]
    assert up[2] > 0.9  # upright


def test_bad_car_parameters_are_rejected() -> None:
    with pytest.raises(SceneError, match='max_steer_rad'):
        CarParams(max_steer_rad=0.0)


def test_a_second_car_is_refused() -> None:
    spec = flat_world('urban').spec
    add_car(spec, StereoRig())
    with pytest.raises(SceneError, match='already has a body'):
        add_car(spec, StereoRig())
