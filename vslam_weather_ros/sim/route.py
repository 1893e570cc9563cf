"""The paper's route as data, and the controller that drives it.

Podtikhov & Saveliev (2024, table 2) define each map's route as ten steps: hold a throttle and a
steering value *until* a coordinate of the car's AirSim pose (X or Y in NED metres, or QW, the
quaternion's w) reaches a target, then the next step; finally the handbrake.  We keep the table
literally, as frozen data, and execute it literally: a step ends the first time its coordinate
*crosses* the target, in whichever direction it was approaching it when the step began, which
is robust to overshoot between two checks and to a coordinate that starts past the target.
QW is taken with the canonical sign w >= 0: after the half turn (yaw 180 deg) w passes through
0 and grows again, which is exactly how steps 6 and 8 (0.68, 0.999) are reached.

QW is read from the *heading* part of the orientation, ``|cos(yaw / 2)|``, by default.  On level
ground (urban) that is the pose's w to within 1e-4.  On a slope the full w is capped by the tilt
alone (a 5 deg slope keeps w below 0.999), so a literal reading could never end step 8 of the
terrain route anywhere but on a flat spot; the targets are headings (0.72 ~ 88 deg, 0.035 ~ 176,
0.68 ~ 266, 0.999 ~ 357), so heading is what we compare.  ``qw_mode='full'`` gives the literal
reading.

The controller is pure Python on a :class:`~vslam_weather_ros.frames.Pose`; it neither knows
MuJoCo nor the renderer, so the same route runs in the physics-only mode used by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Literal

import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import Pose, quat_normalize

Coordinate = Literal['X', 'Y', 'QW']
QwMode = Literal['heading', 'full']


@dataclass(frozen=True)
class RouteStep:
    """Hold ``throttle``/``steering`` until ``coordinate`` crosses ``target`` (None: stop)."""

    action: str
    throttle: float
    steering: float
    coordinate: Coordinate | None
    target: float | None
    handbrake: bool = False


@dataclass(frozen=True)
class Route:
    """One map's step table, as printed in the paper."""

    world: str
    steps: tuple[RouteStep, ...]
    paper_length_m: float

    def as_dict(self) -> dict[str, object]:
        """For ``sequence.yaml``: enough to see which table a sequence was driven by."""
        return {
            'world': self.world,
            'paper_length_m': self.paper_length_m,
            'steps': [{'action': s.action, 'throttle': s.throttle, 'steering': s.steering,
                       'until': s.coordinate, 'target': s.target, 'handbrake': s.handbrake}
                      for s in self.steps],
        }


def _table(world: str, length_m: float, x5: float, y7: float) -> Route:
    fwd, right = 'forward', 'turn right'
    return Route(world=world, paper_length_m=length_m, steps=(
        RouteStep(fwd, 0.7, 0.0, 'X', 115.0),
        RouteStep(right, 0.5, 0.5, 'QW', 0.72),
        RouteStep(fwd, 0.7, 0.0, 'Y', 112.0),
        RouteStep(right, 0.5, 0.5, 'QW', 0.035),
        RouteStep(fwd, 0.7, 0.0, 'X', x5),
        RouteStep(right, 0.5, 0.5, 'QW', 0.68),
        RouteStep(fwd, 0.7, 0.0, 'Y', y7),
        RouteStep(right, 0.5, 0.5, 'QW', 0.999),
        RouteStep(fwd, 0.7, 0.0, 'X', 0.0),
        RouteStep('stop', 0.0, 0.0, None, None, handbrake=True),
    ))


#: The two routes of the paper (table 2); only steps 5 and 7 differ between the maps.
ROUTES: dict[str, Route] = {
    'urban': _table('urban', 745.0, -110.0, 16.5),
    'terrain': _table('terrain', 875.0, -140.0, -30.0),
}


def route_for(world: str) -> Route:
    try:
        return ROUTES[world]
    except KeyError:
        raise SceneError(
            f'no route for world {world!r}; valid: {", ".join(sorted(ROUTES))}') from None


def heading_rad(quat_wxyz: np.ndarray) -> float:
    """Yaw of a NED body orientation (ZYX Euler), radians in (-pi, pi]."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def coordinate_value(T_ned_body: Pose, coordinate: Coordinate,  # noqa: N803
                     qw_mode: QwMode = 'heading') -> float:
    """The AirSim-pose coordinate a step watches (QW with w >= 0, see the module doc)."""
    if coordinate == 'X':
        return float(T_ned_body.position[0])
    if coordinate == 'Y':
        return float(T_ned_body.position[1])
    if coordinate == 'QW':
        if qw_mode == 'full':
            return float(quat_normalize(T_ned_body.quat_wxyz)[0])
        return abs(math.cos(0.5 * heading_rad(T_ned_body.quat_wxyz)))
    raise SceneError(f'unknown route coordinate {coordinate!r}; valid: X, Y, QW')


@dataclass(frozen=True)
class Controls:
    throttle: float
    steering: float
    handbrake: bool


@dataclass(frozen=True)
class StepEvent:
    """Where a step ended: its index, sim time and the value that crossed the target."""

    step: int
    time_s: float
    value: float
    position_ned: tuple[float, float, float]


@dataclass
class RouteController:
    """Executes a :class:`Route`; call :meth:`update` every physics step.

    Attributes:
        qw_mode: how QW is read (``heading`` or ``full``, see the module doc).
        stop_speed_mps: the final handbrake step is done once the car is slower than this.
        step_timeout_s: a step that has not ended after this long (sim time) is an error: a
            world whose ground or obstacles keep the car from reaching a target must fail
            loudly, not drive forever.
    """

    route: Route
    qw_mode: QwMode = 'heading'
    stop_speed_mps: float = 0.05
    step_timeout_s: float = 240.0
    step_index: int = 0
    finished: bool = False
    events: list[StepEvent] = field(default_factory=list)
    _direction: float | None = None
    _step_start_s: float = 0.0

    @property
    def step(self) -> RouteStep:
        return self.route.steps[min(self.step_index, len(self.route.steps) - 1)]

    def controls(self) -> Controls:
        step = self.step
        if self.finished:
            return Controls(0.0, 0.0, True)
        return Controls(step.throttle, step.steering, step.handbrake)

    def update(self, time_s: float, T_ned_body: Pose, speed_mps: float) -> Controls:  # noqa: N803
        """Advance past every step whose condition now holds; return the controls to apply."""
        while not self.finished:
            step = self.step
            if step.coordinate is None:
                if speed_mps < self.stop_speed_mps:
                    self._end(time_s, T_ned_body, speed_mps)
                    self.finished = True
                break
            value = coordinate_value(T_ned_body, step.coordinate, self.qw_mode)
            if self._direction is None:
                self._direction = 1.0 if step.target >= value else -1.0
                self._step_start_s = time_s
            if (value - step.target) * self._direction >= 0.0:
                self._end(time_s, T_ned_body, value)
                continue
            if time_s - self._step_start_s > self.step_timeout_s:
                raise SceneError(
                    f'{self.route.world} route step {self.step_index + 1} ({step.action} until '
                    f'{step.coordinate} crosses {step.target:g}) did not finish within '
                    f'{self.step_timeout_s:g} s of sim time ({step.coordinate} = {value:.3f}); '
                    'the car is stuck or the world does not fit the route')
            break
        return self.controls()

    def _end(self, time_s: float, T_ned_body: Pose, value: float) -> None:  # noqa: N803
        pos = T_ned_body.position
        self.events.append(StepEvent(self.step_index, time_s, float(value),
                                     (float(pos[0]), float(pos[1]), float(pos[2]))))
        self.step_index += 1
        self._direction = None
        self._step_start_s = time_s
