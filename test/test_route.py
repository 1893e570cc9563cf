"""The paper's route: the table as data, the crossing rule, whole drives in physics-only mode."""

from __future__ import annotations

import math
from test.helpers import flat_world, hills_world

import numpy as np
import pytest
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import Pose
from vslam_weather_ros.sim.route import coordinate_value, route_for, RouteController, ROUTES
from vslam_weather_ros.sim.simulator import drive_route, route_legs_ned, RouteResult, SimConfig

#: How far a coordinate can move past its target within one 2 ms physics step (8 m/s car).
X_Y_STEP_TOL_M = 0.05
QW_STEP_TOL = 0.003


def _yaw_pose(x: float, y: float, yaw_rad: float) -> Pose:
    return Pose(np.array([x, y, 0.0]), np.array([math.cos(yaw_rad / 2), 0, 0,
                                                 math.sin(yaw_rad / 2)]))


def test_tables_are_the_papers() -> None:
    for world in ('urban', 'terrain'):
        steps = ROUTES[world].steps
        assert len(steps) == 10
        assert [s.coordinate for s in steps] == ['X', 'QW', 'Y', 'QW', 'X', 'QW', 'Y', 'QW', 'X',
                                                 None]
        assert [s.throttle for s in steps[:9]] == [0.7, 0.5] * 4 + [0.7]
        assert [s.steering for s in steps[:9]] == [0.0, 0.5] * 4 + [0.0]
        assert steps[9].handbrake
    targets = {w: [s.target for s in ROUTES[w].steps[:9]] for w in ROUTES}
    assert targets['urban'] == [115, 0.72, 112, 0.035, -110, 0.68, 16.5, 0.999, 0]
    assert targets['terrain'] == [115, 0.72, 112, 0.035, -140, 0.68, -30, 0.999, 0]
    assert ROUTES['urban'].paper_length_m == 745 and ROUTES['terrain'].paper_length_m == 875
    with pytest.raises(SceneError, match='no route for world'):
        route_for('moon')


def test_qw_is_canonical_and_passes_zero_after_the_half_turn() -> None:
    assert coordinate_value(_yaw_pose(0, 0, 0.0), 'QW') == pytest.approx(1.0)
    # 200 deg: w = cos(100 deg) < 0, canonical |w| = 0.17 on both readings.
    pose = _yaw_pose(0, 0, math.radians(200))
    assert coordinate_value(pose, 'QW') == pytest.approx(abs(math.cos(math.radians(100))))
    assert coordinate_value(pose, 'QW', 'full') == pytest.approx(coordinate_value(pose, 'QW'))
    # A 10 deg pitch lowers the full w, not the heading reading.
    pitch = math.radians(10)
    tilted = Pose(np.zeros(3), np.array([math.cos(pitch / 2), 0, math.sin(pitch / 2), 0]))
    assert coordinate_value(tilted, 'QW') == pytest.approx(1.0)
    assert coordinate_value(tilted, 'QW', 'full') < 0.997


def test_controller_ends_a_step_where_the_coordinate_crosses() -> None:
    ctl = RouteController(ROUTES['urban'])
    xs = np.arange(0.0, 116.0, 0.3)
    for i, x in enumerate(xs):
        c = ctl.update(i * 0.01, _yaw_pose(x, 0, 0), 8.0)
        if x < 115.0:
            assert ctl.step_index == 0 and (c.throttle, c.steering) == (0.7, 0.0)
    assert ctl.step_index == 1 and (c.throttle, c.steering) == (0.5, 0.5)
    assert ctl.events[0].value == pytest.approx(xs[xs >= 115.0][0])
    # Turning right from yaw 0: QW falls; the step ends on the first sample <= 0.72.
    for k, yaw_deg in enumerate(range(0, 100, 2)):
        ctl.update(2.0 + k * 0.01, _yaw_pose(115, 0, math.radians(yaw_deg)), 5.0)
        if ctl.step_index == 2:
            break
    assert math.degrees(2 * math.acos(ctl.events[1].value)) == pytest.approx(yaw_deg)
    assert ctl.events[1].value <= 0.72 < math.cos(math.radians(yaw_deg - 2) / 2)


def test_a_step_approaches_its_target_from_either_side() -> None:
    """'Until X becomes 115' from X = 200 means driving back down to 115, not ending at once."""
    ctl = RouteController(ROUTES['urban'])
    ctl.update(0.0, _yaw_pose(200.0, 0, 0), 8.0)
    assert ctl.step_index == 0
    ctl.update(0.1, _yaw_pose(116.0, 0, 0), 8.0)
    assert ctl.step_index == 0
    ctl.update(0.2, _yaw_pose(114.9, 0, 0), 8.0)
    assert ctl.step_index == 1 and ctl.events[0].value == pytest.approx(114.9)


def test_a_stuck_car_fails_loudly() -> None:
    ctl = RouteController(ROUTES['urban'], step_timeout_s=5.0)
    with pytest.raises(SceneError, match=r'route step 1 .* did not finish within 5 s'):
        for i in range(1000):
            ctl.update(0.1 * i, _yaw_pose(10.0, 0, 0), 0.0)  # a car that never moves


def test_stop_step_finishes_when_the_car_stands() -> None:
    ctl = RouteController(ROUTES['urban'])
    ctl.step_index = 9
    assert ctl.update(0.0, _yaw_pose(0, 0, 0), 3.0).handbrake and not ctl.finished
    c = ctl.update(0.5, _yaw_pose(0, 0, 0), 0.01)
    assert ctl.finished and c.handbrake and c.throttle == 0.0


@pytest.fixture(scope='module')
def flat_drives() -> dict[str, RouteResult]:
    return {w: drive_route(SimConfig(w), world_builder=flat_world) for w in ('urban', 'terrain')}


@pytest.mark.parametrize('world', ['urban', 'terrain'])
def test_each_step_ends_at_its_crossing_and_the_route_closes(
        flat_drives: dict[str, RouteResult], world: str) -> None:
    result = flat_drives[world]
    route = ROUTES[world]
    assert result.finished
    assert [e.step for e in result.events] == list(range(10))
    for event, step in zip(result.events[:9], route.steps[:9]):
        tol = QW_STEP_TOL if step.coordinate == 'QW' else X_Y_STEP_TOL_M
        if step.coordinate == 'QW':
            assert event.value == pytest.approx(step.target, abs=tol)
        else:
            axis = 0 if step.coordinate == 'X' else 1
            assert event.position_ned[axis] == pytest.approx(step.target, abs=tol)
    # Steps 1, 3, 5, 7 put the car on the table's lines.
    final = result.positions_ned[-1]
    assert abs(final[0]) < 5.0  # stopped just past X = 0 by the handbrake
    assert abs(result.events[8].position_ned[0]) < X_Y_STEP_TOL_M
    assert result.events[9].value < 0.05  # the stop step ends standing
    assert abs(result.positions_ned[-1] - result.positions_ned[-2]).max() < 0.01
    # Length within +-15 % of the paper, frames at 30 Hz, flat ground keeps z flat.
    assert result.length_m == pytest.approx(route.paper_length_m, rel=0.15)
    assert result.frame_count == len(np.unique(result.stamps_ns))
    assert np.all(np.diff(result.stamps_ns) == 33_333_333)
    # The paper: urban z varies by ~2.5 cm; here suspension pitch/roll give ~4 cm on a plane.
    assert result.height_range_m < 0.05
    np.testing.assert_allclose(result.positions_ned[0], 0.0, atol=0.01)


def test_route_on_a_heightfield_finishes_and_climbs() -> None:
    result = drive_route(SimConfig('terrain'), world_builder=hills_world)
    assert result.finished
    assert result.height_range_m > 5.0
    assert result.length_m == pytest.approx(ROUTES['terrain'].paper_length_m, rel=0.15)


def test_physics_ignores_weather_and_is_deterministic() -> None:
    from vslam_weather_ros.weather import WeatherParams

    cfg = SimConfig('urban', max_frames=120)
    a = drive_route(cfg, world_builder=flat_world)
    b = drive_route(SimConfig('urban', max_frames=120, weather=WeatherParams(fog=1.0, rain=1.0)),
                    world_builder=flat_world)
    assert np.array_equal(a.positions_ned, b.positions_ned)
    assert np.array_equal(a.quats_wxyz, b.quats_wxyz)
    assert np.array_equal(a.stamps_ns, b.stamps_ns)


def test_loop_restarts_the_route_with_the_same_poses_and_later_stamps() -> None:
    from vslam_weather_ros.sim.route import Route, RouteStep
    from vslam_weather_ros.sim.simulator import Simulator

    short = Route('urban', (RouteStep('forward', 0.7, 0.0, 'X', 5.0),
                            RouteStep('stop', 0.0, 0.0, None, None, handbrake=True)), 5.0)
    sim = Simulator(SimConfig('urban', render=False), world_builder=flat_world, route=short)
    laps: dict[int, list] = {}
    for frame in sim.frames(loop=True):
        laps.setdefault(frame.lap, []).append(frame)
        if frame.lap == 2:
            break
    first, second = laps[0], laps[1]
    assert len(first) == len(second) > 30
    assert second[0].stamp_ns == first[-1].stamp_ns + 33_333_333
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.T_ned_body.position, b.T_ned_body.position)
    moving = max(first, key=lambda f: f.speed_mps)
    assert moving.linear_base_mps[0] == pytest.approx(moving.speed_mps, rel=0.02)  # forward
    assert abs(moving.linear_base_mps[1]) < 0.05


def _distance_to_polyline(points: np.ndarray, legs) -> np.ndarray:  # noqa: ANN001
    best = np.full(len(points), np.inf)
    for a, b in legs:
        a, b = np.asarray(a, float), np.asarray(b, float)
        t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1))
    return best


def test_route_legs_follow_the_drive(flat_drives: dict[str, RouteResult]) -> None:
    result = flat_drives['urban']
    legs = route_legs_ned(result)
    assert len(legs) == 5 and legs[0][0] == (-12.0, 0.0)
    straight = np.isin(result.route_steps, [0, 2, 4, 6, 8])
    assert _distance_to_polyline(result.positions_ned[straight, :2], legs).max() < 4.0


@pytest.mark.parametrize('world', ['urban', 'terrain'])
def test_the_worlds_roads_and_corridors_lie_under_the_driven_route(world: str) -> None:
    """The car must drive on the urban roads (and the terrain's cleared corridor), not beside.

    Tolerance 3 m: the road is 10 m wide, so a car within 3 m of the centre line stays on it.
    """
    from vslam_weather_ros.sim import world as worlds

    result = drive_route(SimConfig(world))
    legs = worlds.URBAN_LEGS_NED if world == 'urban' else worlds.TERRAIN_LEGS_NED
    straight = np.isin(result.route_steps, [0, 2, 4, 6, 8])
    off = _distance_to_polyline(result.positions_ned[straight, :2], legs)
    assert off.max() < 3.0, (
        f'{world}: the car drives up to {off.max():.1f} m off the laid-out centre lines; '
        f'the driven legs are {route_legs_ned(result)}')


@pytest.mark.parametrize('world, seq_ids', [
    ('urban', ['urban_snow_100', 'urban_rain_100', 'urban_leaves_100', 'urban_dust_100']),
    ('terrain', ['terrain_fog_100', 'terrain_snow']),
])
def test_every_weather_of_a_world_drives_the_same_poses(world: str, seq_ids: list[str]) -> None:
    """Real worlds: road cover changes the road texture, never the physics of the drive."""
    from vslam_weather_ros.catalog import parse_sequence_id

    base = drive_route(SimConfig(world, max_frames=90))
    for seq_id in seq_ids:
        other = drive_route(SimConfig(world, max_frames=90,
                                      weather=parse_sequence_id(seq_id).weather))
        assert np.array_equal(other.positions_ned, base.positions_ned), seq_id
        assert np.array_equal(other.quats_wxyz, base.quats_wxyz), seq_id
        assert np.array_equal(other.stamps_ns, base.stamps_ns), seq_id
