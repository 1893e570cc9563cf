"""A MuJoCo physics car with the paper's stereo rig on its roof.

The car mirrors the controls of AirSim's ``CarControls`` so the route table of the paper can be
replayed literally: ``throttle`` in [0, 1], ``steering`` in [-1, 1] (+1 = full right) and a
``handbrake``.  It is a real rigid-body vehicle, not a kinematic path follower, because the
paper's route is defined by *when* coordinates are crossed and the trajectory (turn overshoot,
pitch and roll on terrain) must come out of dynamics:

* a free-floating chassis (1.5 t with the wheels, low centre of mass so it does not tip in the
  tight right turns of the route);
* four wheels, each on a spring-damper suspension slide (MUJOCO_FACTS: a rigid chassis on a
  heightfield rests on two wheels and drifts), the front two on steering hinges;
* collision wheels are spheres: sphere-plane and sphere-heightfield contacts are exact and
  cheap, and a sphere has no rim edge to catch on terrain; a cylinder is drawn for looks;
* all-wheel drive: one motor per wheel spin joint (independent joints act as open
  differentials), wheel spin damping sets the top speed (~8 m/s at throttle 0.7, a suburban
  pace) so no speed regulator is needed; a damper actuator on each spin joint is the handbrake.

The body frame origin is on the ground plane under the chassis centre at rest (the suspension
is preloaded so it rests at its nominal height), so ground-truth height starts at ~0 like the
paper's.  The car geoms are in geom group 3, which MuJoCo does not draw by default: the cameras
sit above the car centre and would otherwise see the bonnet, a static patch that visual odometry
would track as a feature moving with the camera.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import mujoco
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.render import add_stereo_cameras

CAR_BODY = 'car'
CAMERA_NAMES: dict[str, str] = {'left': 'left_camera', 'right': 'right_camera'}
#: Geom group of every car geom; MuJoCo's default ``mjvOption`` draws groups 0-2 only.
CAR_GEOM_GROUP = 3


@dataclass(frozen=True)
class CarParams:
    """Dimensions and dynamics of the car (SI units; defaults give a mid-size saloon).

    ``motor_torque_nm`` is the per-wheel torque at full throttle, ``wheel_damping_nms`` the
    spin damping per wheel: together they set the steady speed
    ``v = throttle * motor_torque_nm / wheel_damping_nms * wheel_radius_m`` on the flat.
    ``max_steer_rad`` is the front-wheel angle at ``|steering| = 1``.
    """

    chassis_mass_kg: float = 1400.0
    wheel_mass_kg: float = 25.0
    chassis_half_size_m: tuple[float, float, float] = (2.25, 0.9, 0.35)
    chassis_bottom_m: float = 0.45
    com_height_m: float = 0.55
    wheelbase_m: float = 2.7
    track_m: float = 1.6
    wheel_radius_m: float = 0.35
    wheel_width_m: float = 0.25
    wheel_friction: float = 1.0
    suspension_stiffness_npm: float = 64_000.0
    suspension_damping_nspm: float = 2_700.0
    suspension_travel_m: float = 0.15
    motor_torque_nm: float = 1000.0
    wheel_damping_nms: float = 30.0
    max_steer_rad: float = 0.6
    steer_stiffness_nmprad: float = 4_000.0
    steer_damping_nmsprad: float = 150.0
    handbrake_damping_nms: float = 3_000.0

    def __post_init__(self) -> None:
        positive = ('chassis_mass_kg', 'wheel_mass_kg', 'wheelbase_m', 'track_m',
                    'wheel_radius_m', 'suspension_stiffness_npm', 'motor_torque_nm',
                    'wheel_damping_nms', 'max_steer_rad')
        for name in positive:
            if not getattr(self, name) > 0:
                raise SceneError(f'car parameter {name}={getattr(self, name)!r} must be > 0')

    @property
    def total_mass_kg(self) -> float:
        return self.chassis_mass_kg + 4 * self.wheel_mass_kg

    def steady_speed_mps(self, throttle: float) -> float:
        """Speed on the flat where drive torque equals spin damping (rolling loss ignored)."""
        return throttle * self.motor_torque_nm / self.wheel_damping_nms * self.wheel_radius_m


@dataclass(frozen=True)
class CarHandles:
    """Names of what :func:`add_car` created, resolved to ids by :meth:`bind`."""

    body: str
    camera_names: tuple[str, str]
    motors: tuple[str, ...]
    steering: tuple[str, ...]
    brakes: tuple[str, ...]
    params: CarParams

    def bind(self, model: mujoco.MjModel) -> CarControl:
        """Ids in a compiled model, for fast per-step control."""
        def ids(kind: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
            out = np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.intp)
            if (out < 0).any():
                raise SceneError(f'compiled model lacks car elements {names}')
            return out

        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.body)
        if body_id < 0:
            raise SceneError(f'compiled model has no car body {self.body!r}')
        jnt = model.body_jntadr[body_id]
        if jnt < 0 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise SceneError(f'car body {self.body!r} has no free joint')
        return CarControl(body_id=body_id, free_dof_adr=int(model.jnt_dofadr[jnt]),
                          motor_ids=ids(act, self.motors),
                          steer_ids=ids(act, self.steering), brake_ids=ids(act, self.brakes))


@dataclass(frozen=True)
class CarControl:
    """Actuator ids of a compiled car; writes AirSim-style controls into ``data.ctrl``."""

    body_id: int
    free_dof_adr: int
    motor_ids: np.ndarray
    steer_ids: np.ndarray
    brake_ids: np.ndarray

    def apply(self, data: mujoco.MjData, throttle: float, steering: float,
              handbrake: bool) -> None:
        """Set the controls; out-of-range values are clipped like AirSim's car API does."""
        data.ctrl[self.motor_ids] = min(max(throttle, 0.0), 1.0)
        data.ctrl[self.steer_ids] = min(max(steering, -1.0), 1.0)
        data.ctrl[self.brake_ids] = 1.0 if handbrake else 0.0

    def speed_mps(self, data: mujoco.MjData) -> float:
        """Linear speed of the chassis (free-joint velocity, world axes)."""
        vel = data.qvel[self.free_dof_adr:self.free_dof_adr + 3]
        return float(math.sqrt(vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2]))


def add_car(spec: mujoco.MjSpec, rig: StereoRig, *,
            start_xy_flu: tuple[float, float] = (0.0, 0.0), start_yaw_rad: float = 0.0,
            ground_z: float = 0.0, drop_m: float = 0.05,
            params: CarParams | None = None) -> CarHandles:
    """Add the car and the stereo cameras to ``spec`` (world frame FLU, z up).

    Args:
        spec: the world, not yet compiled.
        rig: where the cameras go (``rig.mount_ned``) and their field of view.
        start_xy_flu: start position on the ground, MuJoCo world axes.
        start_yaw_rad: heading about +z (0 = looking along world +x).
        ground_z: ground height under the start, so the car is dropped onto it.
        drop_m: start this far above the ground; the simulator lets it settle.
        params: dimensions and dynamics.

    Returns:
        The names of the body, cameras and actuators (bind them after compiling).
    """
    p = params or CarParams()
    if spec.worldbody.find_child(CAR_BODY) is not None:
        raise SceneError(f'the world already has a body named {CAR_BODY!r}')
    half_yaw = 0.5 * start_yaw_rad
    car = spec.worldbody.add_body(
        name=CAR_BODY, pos=[start_xy_flu[0], start_xy_flu[1], ground_z + drop_m],
        quat=[math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)])
    car.add_freejoint(name='car_free')
    hx, hy, hz = p.chassis_half_size_m
    car.explicitinertial = True
    car.mass = p.chassis_mass_kg
    car.ipos = [0.0, 0.0, p.com_height_m]
    car.inertia = [p.chassis_mass_kg / 3.0 * (hy * hy + hz * hz),
                   p.chassis_mass_kg / 3.0 * (hx * hx + hz * hz),
                   p.chassis_mass_kg / 3.0 * (hx * hx + hy * hy)]
    car.add_geom(name='car_chassis', type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                 pos=[0.0, 0.0, p.chassis_bottom_m + hz], rgba=[0.6, 0.1, 0.1, 1.0],
                 group=CAR_GEOM_GROUP, mass=0.0)

    motors, steering, brakes = [], [], []
    wheel_load_n = p.total_mass_kg * 9.81 / 4.0
    spin_inertia = 0.5 * p.wheel_mass_kg * p.wheel_radius_m ** 2
    for tag, x, y in (('fl', 1, 1), ('fr', 1, -1), ('rl', -1, 1), ('rr', -1, -1)):
        hub = car.add_body(name=f'car_{tag}_hub',
                           pos=[x * p.wheelbase_m / 2, y * p.track_m / 2, p.wheel_radius_m])
        hub.explicitinertial = True
        hub.mass = 1.0
        hub.inertia = [0.01, 0.01, 0.01]
        # Preloaded so the static load is carried at q = 0: the body origin rests on the ground.
        hub.add_joint(name=f'car_{tag}_susp', type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                      stiffness=p.suspension_stiffness_npm, damping=p.suspension_damping_nspm,
                      springref=-wheel_load_n / p.suspension_stiffness_npm,
                      limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                      range=[-p.suspension_travel_m, p.suspension_travel_m])
        parent = hub
        if x > 0:
            parent = hub.add_body(name=f'car_{tag}_knuckle')
            parent.explicitinertial = True
            parent.mass = 1.0
            parent.inertia = [0.02, 0.02, 0.02]
            parent.add_joint(name=f'car_{tag}_steer', type=mujoco.mjtJoint.mjJNT_HINGE,
                             axis=[0, 0, 1], damping=10.0, armature=0.5)
            act = spec.add_actuator(name=f'car_{tag}_steer', target=f'car_{tag}_steer',
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            # length = gear * q; the servo drives length -> ctrl, i.e. q = -ctrl * max_steer:
            # +1 turns the wheels right (negative yaw about FLU +z), in radians whatever
            # spec.compiler.degree says.
            gear = -1.0 / p.max_steer_rad
            act.gear = [gear, 0, 0, 0, 0, 0]
            kp = p.steer_stiffness_nmprad * p.max_steer_rad ** 2
            kv = p.steer_damping_nmsprad * p.max_steer_rad ** 2
            act.set_to_position(kp=kp, kv=kv)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-1.0, 1.0]
            steering.append(act.name)
        wheel = parent.add_body(name=f'car_{tag}_wheel')
        wheel.explicitinertial = True
        wheel.mass = p.wheel_mass_kg
        wheel.inertia = [spin_inertia / 2 + 0.1, spin_inertia, spin_inertia / 2 + 0.1]
        wheel.add_joint(name=f'car_{tag}_spin', type=mujoco.mjtJoint.mjJNT_HINGE,
                        axis=[0, 1, 0], damping=p.wheel_damping_nms)
        wheel.add_geom(name=f'car_{tag}_tyre', type=mujoco.mjtGeom.mjGEOM_SPHERE,
                       size=[p.wheel_radius_m, 0, 0], friction=[p.wheel_friction, 0.01, 0.001],
                       group=CAR_GEOM_GROUP, rgba=[0.1, 0.1, 0.1, 0.0], mass=0.0,
                       condim=3)
        wheel.add_geom(name=f'car_{tag}_rim', type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       size=[p.wheel_radius_m, p.wheel_width_m / 2, 0],
                       quat=[math.sqrt(0.5), math.sqrt(0.5), 0, 0], contype=0, conaffinity=0,
                       group=CAR_GEOM_GROUP, rgba=[0.1, 0.1, 0.1, 1.0], mass=0.0)
        spec.add_exclude(bodyname1=CAR_BODY, bodyname2=wheel.name)

        motor = spec.add_actuator(name=f'car_{tag}_motor', target=f'car_{tag}_spin',
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor.set_to_motor()
        # Positive spin about the wheel's +y (left) axis rolls the car forward.
        motor.gear = [p.motor_torque_nm, 0, 0, 0, 0, 0]
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.ctrlrange = [0.0, 1.0]
        motors.append(motor.name)

        brake = spec.add_actuator(name=f'car_{tag}_brake', target=f'car_{tag}_spin',
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        brake.set_to_damper(kv=p.handbrake_damping_nms)
        brake.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        brake.ctrlrange = [0.0, 1.0]
        brakes.append(brake.name)

    add_stereo_cameras(car, rig, (CAMERA_NAMES['left'], CAMERA_NAMES['right']))
    return CarHandles(body=CAR_BODY, camera_names=(CAMERA_NAMES['left'], CAMERA_NAMES['right']),
                      motors=tuple(motors), steering=tuple(steering), brakes=tuple(brakes),
                      params=p)
