"""weather_model: what each level means physically (pure numbers, no rendering)."""

from __future__ import annotations

import math

import pytest

from vslam_weather_ros.catalog import CATALOG_IDS, parse_sequence_id
from vslam_weather_ros.sim.weather_model import (
    DEFAULT_EXPOSURE_S, DUST_VISIBILITY_M, FOG_VISIBILITY_M, KOSCHMIEDER, level_table,
    log_visibility_m, RAIN_FALL_MPS, weather_model)
from vslam_weather_ros.weather import WeatherParams

LEVELS = (0.25, 0.5, 0.75, 1.0)


def _model(**values: float):
    return weather_model(WeatherParams().with_values(**values))


def test_clear_weather_has_no_effect() -> None:
    model = weather_model(WeatherParams())
    assert not model.atmosphere.active
    assert model.particles == ()
    assert not model.road.active
    assert not model.lighting.active
    assert math.isinf(model.atmosphere.visibility_m)


@pytest.mark.parametrize('name', ['fog', 'dust'])
def test_visibility_follows_the_calibrated_table_and_beta_is_koschmieder(name: str) -> None:
    table = FOG_VISIBILITY_M if name == 'fog' else DUST_VISIBILITY_M
    vis = [_model(**{name: level}).atmosphere.visibility_m for level in LEVELS]
    assert vis == pytest.approx([v for _, v in table])
    assert all(a > b for a, b in zip(vis, vis[1:])), vis
    for level, v in zip(LEVELS, vis):
        beta_g = _model(**{name: level}).atmosphere.beta_rgb[1]
        assert beta_g == pytest.approx(KOSCHMIEDER / v)
    # Between rows: log-interpolated (half a step = the geometric mean of the rows).
    for (l0, v0), (l1, v1) in zip(table, table[1:]):
        assert log_visibility_m((l0 + l1) / 2, table) == pytest.approx(math.sqrt(v0 * v1))
    # Continuity below 25 %: extinction linear down to zero.
    assert log_visibility_m(0.125, table) == pytest.approx(2.0 * table[0][1])
    assert math.isinf(log_visibility_m(0.0, table))
    dense = [_model(**{name: level / 100}).atmosphere.visibility_m for level in range(1, 101)]
    assert all(a > b for a, b in zip(dense, dense[1:]))  # strictly thicker with the level


def test_calibrated_fog_and_dust_ranges() -> None:
    """The Table-3 calibration (docs/weather.md): dust keeps the hills to 50 %, then closes in."""
    assert _model(fog=0.25).atmosphere.visibility_m == pytest.approx(600.0)
    assert _model(fog=1.0).atmosphere.visibility_m == pytest.approx(35.0)
    assert _model(dust=0.5).atmosphere.visibility_m > _model(fog=0.5).atmosphere.visibility_m
    assert _model(dust=1.0).atmosphere.visibility_m == pytest.approx(40.0)
    # Dense dust hides distant structure: transmittance at 150 m below 5 % from 75 % on.
    beta = _model(dust=0.75).atmosphere.beta_rgb
    assert max(math.exp(-b * 150.0) for b in beta) < 0.05


def test_dust_attenuates_blue_more_than_red_with_ochre_airlight_and_warm_dim_sun() -> None:
    model = _model(dust=0.5)
    r, g, b = model.atmosphere.beta_rgb
    assert b > g > r > 0
    ar, ag, ab = model.atmosphere.airlight_rgb
    assert ar > ag > ab
    assert model.lighting.sun_scale < 0.8
    assert model.lighting.tint_rgb[0] > model.lighting.tint_rgb[2]
    assert _model(fog=0.5).atmosphere.grey


def test_rain_streak_length_is_fall_speed_times_exposure() -> None:
    rain = next(sp for sp in _model(rain=0.5).particles if sp.kind == 'rain')
    length = 2.0 * rain.size_m[2]
    speed = math.sqrt(sum(v * v for v in rain.velocity_mps))
    assert length == pytest.approx(speed * DEFAULT_EXPOSURE_S)
    assert speed >= RAIN_FALL_MPS
    assert rain.rgba[3] < 1.0  # translucent streaks
    slow = weather_model(WeatherParams(rain=0.5), exposure_s=1 / 120).particles[0]
    assert 2.0 * slow.size_m[2] == pytest.approx(speed / 120)


@pytest.mark.parametrize('kind', ['rain', 'snow', 'leaves', 'dust'])
def test_particle_density_scales_with_level(kind: str) -> None:
    counts = []
    for level in LEVELS:
        species = {sp.kind: sp for sp in _model(**{kind: level}).particles}
        counts.append(species[kind].count)
        assert species[kind].density_per_m3 > 0
    assert counts == sorted(counts) and counts[0] < counts[-1]
    assert counts[-1] == pytest.approx(4 * counts[0], rel=0.02)


def test_snow_drifts_slowly_and_leaves_tumble() -> None:
    snow = _model(snow=1.0).particles[0]
    assert 0.5 <= -snow.velocity_mps[2] <= 2.0
    assert math.hypot(*snow.velocity_mps[:2]) > 0.5  # wind
    leaves = _model(leaves=1.0).particles[0]
    assert leaves.tumble_rad_s > 0
    assert leaves.size_m[2] < 0.1 * leaves.size_m[0]  # flat


def test_overcast_lighting_for_precipitation() -> None:
    for name in ('rain', 'snow'):
        light = _model(**{name: 0.5}).lighting
        assert light.sun_scale < 1.0 and light.ambient_scale > 1.0


def test_road_cover_fraction_equals_level() -> None:
    road = _model(road_wetness=0.25, road_snow=0.5, road_leaves=0.75).road
    assert (road.wet, road.snow, road.leaves) == (0.25, 0.5, 0.75)


def test_every_catalog_id_has_a_model_matching_its_family() -> None:
    for seq_id in CATALOG_IDS:
        spec = parse_sequence_id(seq_id)
        model = weather_model(spec.weather)
        kinds = {sp.kind for sp in model.particles}
        if spec.family in ('snow', 'rain', 'leaves'):
            assert spec.family in kinds, seq_id
        if spec.family in ('fog', 'dust'):
            assert model.atmosphere.visibility_m < 1000.0, seq_id
        if spec.family == 'default':
            assert not model.atmosphere.active and not kinds


def test_level_table_rows_for_the_docs() -> None:
    rows = level_table()
    assert {row['parameter'] for row in rows} == {'fog', 'dust', 'rain', 'snow', 'leaves'}
    fog75 = next(r for r in rows if r['parameter'] == 'fog' and r['level'] == 0.75)
    assert 50.0 < fog75['visibility_m'] < 120.0


def test_lighting_is_applied_from_captured_base_and_never_compounds() -> None:
    import mujoco
    import numpy as np

    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.sim.effects import build_hooks

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><light diffuse="0.8 0.8 0.8" ambient="0.3 0.3 0.3"/>'
        '</worldbody></mujoco>')
    rig = StereoRig.paper(64, 48)
    scene_hooks, image_hooks = build_hooks(model, rig, WeatherParams(dust=1.0), 0)
    dusty = model.light_diffuse.copy()
    assert dusty[0, 0] < 0.8 and dusty[0, 2] < dusty[0, 0]  # dimmer and warm (less blue)
    assert scene_hooks and image_hooks
    build_hooks(model, rig, WeatherParams(dust=1.0), 0)
    assert np.allclose(model.light_diffuse, dusty)  # same weather twice: same lights
    assert build_hooks(model, rig, WeatherParams(), 0) == ([], [])
    assert np.allclose(model.light_diffuse, 0.8) and np.allclose(model.light_ambient, 0.3)
