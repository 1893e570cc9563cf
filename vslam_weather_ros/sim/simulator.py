"""The simulator loop: world + car, physics at ~2 ms, a stereo capture every 1/rate s.

One :class:`Simulator` is one drive of one route.  It builds the world (seeded), adds the car,
compiles, lets the car settle on the ground with the handbrake on, then alternates *capture* and
*physics*: at each capture it reads the ground-truth car pose and, unless in physics-only mode,
renders both cameras from that same state; then it steps the physics to the next capture time,
running the route controller at every physics step (crossings are caught to within 2 ms).

Why poses cannot depend on the weather: weather enters only through the world's materials and the
render hooks (particles drawn into the scene copy, fog applied to pixels).  Nothing the renderer
does is written back into ``mjData``; physics never sees the weather, so every sequence of a world
shares the exact same poses and stamps, and physics-only runs give the poses of every sequence.

Stamps are integers: ``epoch_ns + index * period_ns`` with ``period_ns = round(1e9 / rate_hz)``;
the physics step is ``period / n`` for the smallest ``n`` that keeps it <= ``physics_dt_s``, so
every capture falls exactly on a step boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Any, Callable, Iterator, Protocol, Sequence

import mujoco
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import ROAD_PARAMETERS
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import base_flu_to_body_ned, Pose
from vslam_weather_ros.sim.route import Route, route_for, RouteController, StepEvent
from vslam_weather_ros.sim.vehicle import add_car, CarControl, CarHandles, CarParams
from vslam_weather_ros.sim.world import build_world, set_offscreen_size
from vslam_weather_ros.weather import WeatherParams

#: 2023-11-14T22:13:20Z: a fixed, recognisable epoch so stamps are the same in every run.
DEFAULT_EPOCH_NS = 1_700_000_000_000_000_000


class WorldLike(Protocol):
    """What :func:`vslam_weather_ros.sim.world.build_world` returns (only what we use)."""

    spec: mujoco.MjSpec
    extent_m: float
    name: str

    def ground_height(self, x_ned: float, y_ned: float) -> float: ...


#: ``build_world(world, *, seed, weather) -> WorldLike`` (tests pass bare grounds).
WorldBuilder = Callable[..., WorldLike]
#: ``(model, rig, weather, seed) -> (scene_hooks, image_hooks)`` for the renderer.
HookFactory = Callable[[mujoco.MjModel, StereoRig, WeatherParams, int],
                       tuple[Sequence[Any], Sequence[Any]]]


@dataclass(frozen=True)
class SimConfig:
    """Everything that decides a drive; equal configs give bit-identical frames.

    Attributes:
        world: ``urban`` or ``terrain`` (selects world and route).
        seed: world layout and texture seed; weather effects derive theirs from it.
        weather: the eight AirSim intensities (pixels only, never physics).
        rig: camera resolution and intrinsics.
        rate_hz: captures per second of simulated time.
        epoch_ns: stamp of frame 0.
        max_frames: stop after this many captures (None: at the end of the route).
        physics_dt_s: largest physics step.
        settle_s: handbrake time before frame 0, so the suspension is at rest at the start.
        render: False gives poses only (fast: a whole route in seconds).
    """

    world: str
    seed: int = 0
    weather: WeatherParams = field(default_factory=WeatherParams)
    rig: StereoRig = field(default_factory=StereoRig)
    rate_hz: float = 30.0
    epoch_ns: int = DEFAULT_EPOCH_NS
    max_frames: int | None = None
    physics_dt_s: float = 0.002
    settle_s: float = 1.0
    render: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0.1 <= self.rate_hz <= 1000.0):
            raise SceneError(f'rate_hz={self.rate_hz!r} must be in [0.1, 1000]')
        if not 1e-4 <= self.physics_dt_s <= 0.01:
            raise SceneError(f'physics_dt_s={self.physics_dt_s!r} must be in [0.0001, 0.01]')
        if self.max_frames is not None and self.max_frames < 1:
            raise SceneError(f'max_frames={self.max_frames!r} must be >= 1 (or None)')
        if self.seed < 0:
            raise SceneError(f'seed={self.seed!r} must be >= 0')

    @property
    def period_ns(self) -> int:
        return int(round(1e9 / self.rate_hz))

    def stamp_ns(self, index: int) -> int:
        return int(self.epoch_ns) + index * self.period_ns


@dataclass(frozen=True)
class SimFrame:
    """One capture: ground truth and (unless physics-only) the rendered stereo buffers."""

    index: int
    stamp_ns: int
    T_ned_body: Pose  # noqa: N815 - car pose, AirSim NED, origin at the start
    speed_mps: float
    #: Car velocity in its own FLU frame (``base_link``, REP-105 odometry twist).
    linear_base_mps: np.ndarray
    angular_base_radps: np.ndarray
    route_step: int
    lap: int
    #: ``render.StereoFrameBuffers``, reused: valid until the next frame is requested.
    buffers: Any | None


def weather_hooks(model: mujoco.MjModel, rig: StereoRig, weather: WeatherParams,
                  seed: int) -> tuple[Sequence[Any], Sequence[Any]]:
    """The default hook factory: :func:`vslam_weather_ros.sim.effects.build_hooks`.

    Clear weather gives no hooks; imported lazily so physics-only runs never load the effects.
    """
    from vslam_weather_ros.sim.effects import build_hooks

    return build_hooks(model, rig, weather, seed)


def _steps_per_frame(period_ns: int, physics_dt_s: float) -> int:
    return max(1, math.ceil(period_ns * 1e-9 / physics_dt_s - 1e-9))


class Simulator:
    """Drive one route; iterate for :class:`SimFrame` objects (a generator, single use).

    Args:
        config: the drive.
        hook_factory: makes the renderer's scene/image hooks (weather); default
            :func:`weather_hooks`.
        world_builder: ``build_world(world, *, seed, weather)``; default the package's worlds.
        car_params: vehicle dynamics.
        route: step table (default: the paper's for ``config.world``).
    """

    def __init__(self, config: SimConfig, *, hook_factory: HookFactory | None = None,
                 world_builder: WorldBuilder | None = None,
                 car_params: CarParams | None = None, route: Route | None = None) -> None:
        self.config = config
        self.route = route or route_for(config.world)
        builder = world_builder or build_world
        self.world = builder(config.world, seed=config.seed, weather=config.weather)
        spec: mujoco.MjSpec = self.world.spec
        ground_z = float(self.world.ground_height(0.0, 0.0))
        self.car: CarHandles = add_car(spec, config.rig, ground_z=ground_z, params=car_params)
        self.steps_per_frame = _steps_per_frame(config.period_ns, config.physics_dt_s)
        spec.option.timestep = config.period_ns * 1e-9 / self.steps_per_frame
        # Implicit in velocity: the handbrake and steering servo dampers are stiff at 2 ms.
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        set_offscreen_size(spec, config.rig.width, config.rig.height)
        try:
            self.model = spec.compile()
        except Exception as err:  # MuJoCo raises ValueError with its compiler message
            raise SceneError(f'{config.world} world with car does not compile: {err}') from err
        self.data = mujoco.MjData(self.model)
        self.control: CarControl = self.car.bind(self.model)
        self.controller = RouteController(self.route)
        self._origin_flu = np.zeros(3)
        self._renderer = None
        self._hook_factory = hook_factory or weather_hooks
        self.weather = config.weather
        if config.render:
            from vslam_weather_ros.sim.render import StereoFrameBuffers

            self._renderer = self.build_renderer()
            self._buffers = StereoFrameBuffers.allocate(config.rig.width, config.rig.height)
        self._settle()

    def build_renderer(self) -> Any:
        """A ``StereoRenderer`` of this model with the weather's hooks and lights.

        The simulator's own renderer comes from here; so does the one of each camera process
        in parallel generation, which replays this simulator's states (:meth:`state`).
        """
        from vslam_weather_ros.sim.render import StereoRenderer

        cfg = self.config
        scene_hooks, image_hooks = self._hook_factory(self.model, cfg.rig, self.weather,
                                                      cfg.seed)
        return StereoRenderer(self.model, cfg.rig, self.car.camera_names,
                              scene_hooks=tuple(scene_hooks), image_hooks=tuple(image_hooks))

    #: What :meth:`state` captures: enough to recompute every pose and camera exactly.
    STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    def state(self) -> np.ndarray:
        """The physics state now (time, qpos, qvel, act, controls...), float64 vector."""
        out = np.empty(mujoco.mj_stateSize(self.model, self.STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, out, self.STATE_SPEC)
        return out

    def load_state(self, state: np.ndarray) -> None:
        """Set the state from :meth:`state` and recompute positions and cameras.

        With a simulator of the same config, rendering now gives that frame's pixels bit for
        bit (every pose is a function of the state).
        """
        mujoco.mj_setState(self.model, self.data, state, self.STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ physics

    def _settle(self) -> None:
        mujoco.mj_forward(self.model, self.data)
        n = int(round(self.config.settle_s / self.model.opt.timestep))
        for _ in range(n):
            self.control.apply(self.data, 0.0, 0.0, True)
            mujoco.mj_step(self.model, self.data)
        # mj_step leaves positions/cameras of the state *before* its last step: recompute.
        mujoco.mj_forward(self.model, self.data)
        pos = self.data.xpos[self.control.body_id]
        # NED origin: the start point at the settled body height, as AirSim's (0, 0, 0).
        self._origin_flu = np.array([0.0, 0.0, float(pos[2])])
        self._t0 = float(self.data.time)
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._start_state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, self._start_state, spec)

    def _restart(self) -> None:
        """Back to the settled start (for looping): same state, fresh route controller."""
        mujoco.mj_setState(self.model, self.data, self._start_state,
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self.controller = RouteController(self.route)

    def set_weather(self, weather: WeatherParams, renderer: Any | None = None) -> None:
        """Change the weather of the pixels from the next frame on (live sim node).

        Falling particles, fog/dust and lights come from hooks and change at once; road cover
        is baked into the world's road texture, so a change of road_* needs a new simulator.
        ``renderer`` is the one whose hooks are replaced: by default this simulator's own; a
        camera process passes the renderer it made with :meth:`build_renderer`.

        Raises:
            SceneError: a road cover change (restart with the new weather instead).
        """
        built = self.config.weather
        for name in ROAD_PARAMETERS:
            if getattr(weather, name) != getattr(built, name):
                raise SceneError(f'{name} is baked into the road texture at start-up '
                                 f'({getattr(built, name):g}); restart the simulator to change it')
        target = renderer if renderer is not None else self._renderer
        if target is not None:
            scene_hooks, image_hooks = self._hook_factory(self.model, self.config.rig, weather,
                                                          self.config.seed)
            target.scene_hooks = list(scene_hooks)
            target.image_hooks = list(image_hooks)
        self.weather = weather

    def pose_ned(self) -> Pose:
        """Car body pose now, AirSim NED (x north = forward at start, y right, z down)."""
        body = self.control.body_id
        T_map_base = Pose(self.data.xpos[body] - self._origin_flu,  # noqa: N806
                          np.array(self.data.xquat[body]))
        return base_flu_to_body_ned(T_map_base)

    def _step_frame(self) -> None:
        data, model, ctl = self.data, self.model, self.control
        for _ in range(self.steps_per_frame):
            c = self.controller.update(data.time - self._t0, self.pose_ned(),
                                       ctl.speed_mps(data))
            ctl.apply(data, c.throttle, c.steering, c.handbrake)
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)  # capture at the new state, not one step behind
        if not np.isfinite(data.qpos).all():
            raise SceneError(f'{self.config.world}: physics diverged at t={data.time:.3f} s')

    # ------------------------------------------------------------------ capture loop

    @property
    def events(self) -> list[StepEvent]:
        """Where each route step ended so far (sim time from frame 0)."""
        return self.controller.events

    def __iter__(self) -> Iterator[SimFrame]:
        return self.frames()

    def _velocity_base(self) -> tuple[np.ndarray, np.ndarray]:
        vel = np.empty(6)  # [angular, linear] in the body's own frame
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY,
                                 self.control.body_id, vel, 1)
        return vel[3:].copy(), vel[:3].copy()

    def frames(self, *, loop: bool = False) -> Iterator[SimFrame]:
        """Captures until the route ends (or ``max_frames``); ``loop`` restarts the route.

        Stamps keep increasing across laps; poses repeat (same physics from the same start).
        """
        cfg = self.config
        index = 0
        lap = 0
        while True:
            buffers = (self._renderer.render(self.data, self._buffers)
                       if self._renderer is not None else None)
            linear, angular = self._velocity_base()
            yield SimFrame(index, cfg.stamp_ns(index), self.pose_ned(),
                           self.control.speed_mps(self.data), linear, angular,
                           self.controller.step_index, lap, buffers)
            index += 1
            if cfg.max_frames is not None and index >= cfg.max_frames:
                return
            if self.controller.finished:
                if not loop:
                    return
                self._restart()
                lap += 1
                continue
            self._step_frame()

    def close(self) -> None:
        if self._renderer is not None and hasattr(self._renderer, 'close'):
            self._renderer.close()
        self._renderer = None

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class RouteResult:
    """A physics-only drive: the trajectory the sequences of a world share."""

    world: str
    stamps_ns: np.ndarray
    positions_ned: np.ndarray
    quats_wxyz: np.ndarray
    events: tuple[StepEvent, ...]
    finished: bool
    #: Route step (0-based) each frame was captured in.
    route_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def frame_count(self) -> int:
        return len(self.stamps_ns)

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions_ned, axis=0), axis=1).sum())

    @property
    def duration_s(self) -> float:
        return float(self.stamps_ns[-1] - self.stamps_ns[0]) * 1e-9

    @property
    def height_range_m(self) -> float:
        z = self.positions_ned[:, 2]
        return float(z.max() - z.min())


def drive_route(config: SimConfig, **kwargs: Any) -> RouteResult:
    """Run the route without rendering; returns poses at the capture instants."""
    sim = Simulator(replace(config, render=False), **kwargs)
    stamps, pos, quat, steps = [], [], [], []
    for frame in sim:
        stamps.append(frame.stamp_ns)
        pos.append(frame.T_ned_body.position)
        quat.append(frame.T_ned_body.quat_wxyz)
        steps.append(frame.route_step)
    return RouteResult(config.world, np.array(stamps, dtype=np.int64), np.array(pos),
                       np.array(quat), tuple(sim.events), sim.controller.finished,
                       np.array(steps, dtype=np.int64))


Leg = tuple[tuple[float, float], tuple[float, float]]


def route_legs_ned(result: RouteResult, *, settle_s: float = 2.0,
                   extend_m: float = 12.0) -> tuple[Leg, ...]:
    """The straight legs the car actually drives, as a polyline of NED (x, y) segments.

    For laying a world out around the route (roads, corridors): each forward step's positions,
    after ``settle_s`` of the step (the end of the previous turn), get a least-squares line;
    consecutive lines meet at the corners. The first segment starts ``extend_m`` behind the
    start, the last ends ``extend_m`` past the stop. Same shape as ``world.URBAN_LEGS_NED``.
    """
    lines = []
    for step in sorted({int(s) for s in result.route_steps}):
        if result.route_steps.size == 0 or step % 2:
            continue  # turns are odd (0-based) steps; the handbrake step is 9
        rows = np.flatnonzero(result.route_steps == step)
        period_ns = int(result.stamps_ns[1] - result.stamps_ns[0])
        skip = int(settle_s * 1e9 / period_ns) if step else 0
        pts = result.positions_ned[rows[skip:] if len(rows) > skip + 2 else rows, :2]
        if len(pts) < 2:
            continue
        centre = pts.mean(axis=0)
        direction = np.linalg.svd(pts - centre)[2][0]
        if direction @ (pts[-1] - pts[0]) < 0:
            direction = -direction
        lines.append((centre, direction))
    if len(lines) < 2:
        raise SceneError('route_legs_ned needs a drive with at least two straight legs')
    corners = [lines[0][0] + lines[0][1] * (
        (np.array([0.0, 0.0]) - lines[0][0]) @ lines[0][1] - extend_m)]
    for (c1, d1), (c2, d2) in zip(lines, lines[1:]):
        t = np.linalg.solve(np.column_stack([d1, -d2]), c2 - c1)
        corners.append(c1 + t[0] * d1)
    last_c, last_d = lines[-1]
    corners.append(last_c + last_d * ((result.positions_ned[-1, :2] - last_c) @ last_d
                                      + extend_m))
    pts = [(round(float(p[0]), 2), round(float(p[1]), 2)) for p in corners]
    return tuple(zip(pts[:-1], pts[1:]))
