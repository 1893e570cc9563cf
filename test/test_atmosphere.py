"""AtmosphereHook: Koschmieder's law per pixel, checked against an independent numpy formula."""

from __future__ import annotations

import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.atmosphere import AtmosphereHook, ray_range_factor
from vslam_weather_ros.sim.weather_model import Atmosphere, weather_model
from vslam_weather_ros.weather import WeatherParams

RIG = StereoRig.paper(160, 120)


def _scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random texture, depth growing 1 -> 300 m from bottom to top, top rows are sky."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (RIG.height, RIG.width, 3), dtype=np.uint8)
    depth = np.repeat(np.geomspace(300.0, 1.0, RIG.height, dtype=np.float32)[:, None],
                      RIG.width, axis=1)
    depth[:10] = np.inf
    return rgb, depth


def _apply(weather: WeatherParams, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    out = rgb.copy()
    AtmosphereHook(weather_model(weather).atmosphere, RIG).apply(out, depth, 'left_camera')
    return out


def test_ray_factor_converts_planar_depth_to_range() -> None:
    factor = ray_range_factor(RIG)
    assert factor.shape == (RIG.height, RIG.width) and factor.dtype == np.float32
    # Corner pixel centre: u = (0.5 - cx) / fx, v = (0.5 - cy) / fy.
    u = (0.5 - RIG.cx) / RIG.fx
    v = (0.5 - RIG.cy) / RIG.fy
    assert factor[0, 0] == pytest.approx(np.sqrt(1 + u * u + v * v), rel=1e-6)
    assert factor.min() == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize('weather', [WeatherParams(fog=0.5), WeatherParams(dust=0.75),
                                     WeatherParams(rain=1.0, fog=0.25)])
def test_matches_koschmieder_reference(weather: WeatherParams) -> None:
    rgb, depth = _scene()
    out = _apply(weather, rgb, depth)
    atm = weather_model(weather).atmosphere
    range_m = depth.astype(np.float64) * ray_range_factor(RIG)
    t = np.exp(-np.asarray(atm.beta_rgb)[None, None, :] * range_m[..., None])
    air = np.round(atm.airlight_rgb)
    expected = rgb * t + air * (1.0 - t)
    assert np.abs(out.astype(float) - expected).max() <= 1.0


def test_sky_becomes_airlight_exactly() -> None:
    rgb, depth = _scene()
    for weather in (WeatherParams(fog=0.25), WeatherParams(dust=1.0), WeatherParams(snow=0.5)):
        out = _apply(weather, rgb, depth)
        air = np.round(weather_model(weather).atmosphere.airlight_rgb).astype(np.uint8)
        assert (out[:10] == air).all()


def _contrast(img: np.ndarray) -> float:
    return float(img.astype(np.float32).std())


def test_contrast_falls_with_level_and_with_distance() -> None:
    rgb, depth = _scene(1)
    for family in ('fog', 'dust'):
        outs = [_apply(WeatherParams().with_values(**{family: lv}), rgb, depth)
                for lv in (0.25, 0.5, 0.75, 1.0)]
        # Ground part only (rows 10..): sky is constant anyway.
        contrasts = [_contrast(o[10:]) for o in outs]
        assert all(a > b for a, b in zip(contrasts, contrasts[1:])), (family, contrasts)
        # In one frame: near rows (bottom) keep more contrast than far rows (top); at 75 %
        # (fog 60 m, dust 100 m): dust 50 % is a 600 m haze that barely marks this scene.
        thick = outs[2]
        near, far = _contrast(thick[-20:]), _contrast(thick[10:30])
        assert near > 2.0 * far, (family, near, far)


def test_dust_shifts_hue_towards_ochre() -> None:
    rgb, depth = _scene(2)
    grey = np.full_like(rgb, 128)
    out = _apply(WeatherParams(dust=0.5), grey, depth).astype(float)
    assert (out[..., 0].mean() - out[..., 2].mean()) > 20.0
    fog = _apply(WeatherParams(fog=0.5), grey, depth).astype(float)
    assert abs(fog[..., 0].mean() - fog[..., 2].mean()) < 8.0


def test_both_cameras_share_the_law() -> None:
    rgb, depth = _scene(3)
    hook = AtmosphereHook(weather_model(WeatherParams(fog=0.75)).atmosphere, RIG)
    a, b = rgb.copy(), rgb.copy()
    hook.apply(a, depth, 'left_camera')
    hook.apply(b, depth, 'right_camera')
    assert np.array_equal(a, b)


def test_bad_inputs_are_scene_errors() -> None:
    with pytest.raises(SceneError, match='beta > 0'):
        AtmosphereHook(Atmosphere(), RIG)
    hook = AtmosphereHook(weather_model(WeatherParams(fog=0.5)).atmosphere, RIG)
    with pytest.raises(SceneError, match='does not match the rig'):
        hook.apply(np.zeros((10, 10, 3), np.uint8), np.ones((10, 10), np.float32), 'left')


def _seven_passes(atm: Atmosphere, rig: StereoRig, rgb: np.ndarray,
                  depth: np.ndarray) -> np.ndarray:
    """The hook as it was before the strips (2026-12-15): whole image, three exps a pixel."""
    import cv2

    shape = depth.shape
    rng = np.empty(shape, np.float32)
    t = np.empty(shape + (3,), np.float32)
    diff = np.empty(shape + (3,), np.float32)
    neg_beta = tuple(-float(b) for b in atm.beta_rgb) + (0.0,)
    air = tuple(float(a) for a in np.clip(np.round(atm.airlight_rgb), 0, 255)) + (0.0,)
    out = rgb.copy()
    cv2.multiply(depth, ray_range_factor(rig), dst=rng)
    cv2.merge([rng, rng, rng], dst=t)
    cv2.multiply(t, neg_beta, dst=t)
    cv2.max(t, (-30.0,) * 4, dst=t)
    cv2.exp(t, dst=t)
    cv2.subtract(out, air, dst=diff, dtype=cv2.CV_32F)
    cv2.multiply(diff, t, dst=diff)
    cv2.add(diff, air, dst=out, dtype=cv2.CV_8U)
    return out


@pytest.mark.parametrize('weather', [
    WeatherParams(rain=0.5), WeatherParams(snow=0.5), WeatherParams(fog=1.0),
    WeatherParams(dust=1.0), WeatherParams(dust=0.25, rain=1.0), WeatherParams(fog=0.25)])
def test_strips_and_grey_path_are_bit_identical_to_the_seven_pass_version(
        weather: WeatherParams) -> None:
    # 130 rows: two full strips and a remainder; depths from 0 to 5 km, a fifth of it sky.
    rig = StereoRig.paper(200, 130)
    rng = np.random.default_rng(7)
    atm = weather_model(weather).atmosphere
    hook = AtmosphereHook(atm, rig)
    assert hook._grey == (weather.dust == 0)
    for scale in (1.0, 40.0, 300.0, 5000.0):
        rgb = rng.integers(0, 256, (rig.height, rig.width, 3), dtype=np.uint8)
        depth = (rng.random((rig.height, rig.width), dtype=np.float32) * scale)
        depth[rng.random(depth.shape) < 0.2] = np.inf
        depth[:7] = depth[50:53] = depth[-1:] = np.inf  # all-sky rows: runs of 7, 3 and 1
        out = rgb.copy()
        hook.apply(out, depth, 'left_camera')
        assert np.array_equal(out, _seven_passes(atm, rig, rgb, depth)), scale
