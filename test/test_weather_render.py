"""Weather through real MuJoCo rendering: particle disparity, fog/dust, SGBM, determinism.

Everything goes through :class:`StereoRenderer` with the weather hooks, on the CPU (EGL/Mesa).
Images are small (160x120 or 320x240, same field of view as the paper's rig).
"""

from __future__ import annotations

import functools
from test.test_render import _place_rig, _scene  # the render tests' minimal scene

import cv2
import mujoco
import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import FALLING_INTENSITY
from vslam_weather_ros.sim.effects import WeatherPreview
from vslam_weather_ros.sim.particle_skins import add_particle_skins
from vslam_weather_ros.sim.particles import ParticleHook
from vslam_weather_ros.sim.render import StereoRenderer
from vslam_weather_ros.sim.weather_model import ParticleSpecies, weather_model
from vslam_weather_ros.weather import WeatherParams

pytestmark = pytest.mark.render
SMALL = StereoRig.paper(160, 120)
MID = StereoRig.paper(320, 240)


@functools.lru_cache(maxsize=None)
def _frame(weather: str, width: int = 160, time_s: float = 1.0, seed: int = 3):
    """(left_rgb, right_rgb, left_depth, right_depth) of urban, rig 20 m down the first leg."""
    rig = StereoRig.paper(width, width * 3 // 4)
    with WeatherPreview('urban', WeatherParams.parse(weather), seed=seed, rig=rig) as preview:
        out = preview.render(time_s)
        return (out.left_rgb.copy(), out.right_rgb.copy(), out.left_depth_m.copy(),
                out.right_depth_m.copy())


def test_one_particle_lands_at_the_stereo_disparity_of_its_depth() -> None:
    """Render a single big flake; its centroid shift left->right equals fx * B / z."""
    model = _scene(lambda spec: None, rig=MID)
    data = _place_rig(model, [0.0, 0.0, 0.0])
    species = ParticleSpecies(kind='snow', count=1, box_m=(3.0, 3.0, 1.5), size_m=(0.25,) * 3,
                              velocity_mps=(0.0, 0.0, 0.0), rgba=(1.0, 1.0, 1.0, 1.0),
                              emission=1.0)
    hook = ParticleHook([species], seed=11)
    data.time = 0.0
    p_world = hook.world_particles(data)[0][0][0]
    with StereoRenderer(model, MID) as plain, \
            StereoRenderer(model, MID, scene_hooks=[hook]) as hooked:
        sky = plain.render(data)
        flake = hooked.render(data)
        sky_l, sky_r = sky.left_rgb.copy(), sky.right_rgb.copy()
    centroids, depths = [], []
    for cam, (img, ref, depth) in enumerate([(flake.left_rgb, sky_l, flake.left_depth_m),
                                             (flake.right_rgb, sky_r, flake.right_depth_m)]):
        mask = np.abs(img.astype(int) - ref.astype(int)).max(axis=2) > 40
        assert 20 < mask.sum() < 2000, mask.sum()
        rows, cols = np.nonzero(mask)
        centroids.append((cols.mean() + 0.5, rows.mean() + 0.5))  # continuous pixel coords
        depths.append(float(np.median(depth[mask])))
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, 'left_camera')
    rel = p_world - data.cam_xpos[cam_id]
    rot = data.cam_xmat[cam_id].reshape(3, 3)
    x_mj, y_mj, z_mj = rel @ rot  # MuJoCo camera frame: x right, y up, looking along -z
    z = -z_mj
    u_pred = MID.fx * x_mj / z + MID.cx
    v_pred = MID.fy * -y_mj / z + MID.cy
    (ul, vl), (ur, vr) = centroids
    assert ul - ur == pytest.approx(MID.fx * MID.baseline_m / z, abs=0.3)
    assert vl == pytest.approx(vr, abs=0.2)
    assert (ul, vl) == pytest.approx((u_pred, v_pred), abs=0.5)
    # The flake is opaque: the depth image sees it (front surface ~ z - r).
    assert depths[0] == pytest.approx(z - 0.25, abs=0.15)


def _luma(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)


@pytest.mark.parametrize('family', ['fog', 'dust'])
def test_rendered_contrast_falls_with_level_and_sky_is_airlight(family: str) -> None:
    """Contrast = mean local gradient over the scene (not the sky nor the horizon edge)."""
    def contrast(left: np.ndarray, depth: np.ndarray) -> float:
        luma = _luma(left)
        grad = cv2.magnitude(cv2.Sobel(luma, cv2.CV_32F, 1, 0), cv2.Sobel(luma, cv2.CV_32F, 0, 1))
        scene = cv2.erode(np.isfinite(depth).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        return float(grad[scene].mean())

    clear = _frame('clear')
    contrasts = [contrast(clear[0], clear[2])]
    for level in (0.25, 0.5, 0.75, 1.0):
        weather = f'{family}={level}'
        left, _, depth, _ = _frame(weather)
        contrasts.append(contrast(left, depth))
        air = np.round(weather_model(WeatherParams.parse(weather)).atmosphere.airlight_rgb)
        sky = np.isinf(depth)
        assert sky.sum() > 100
        assert (left[sky] == air.astype(np.uint8)).all()
    assert all(a > b for a, b in zip(contrasts, contrasts[1:])), contrasts


def test_near_pixels_are_less_attenuated_than_far_ones() -> None:
    weather = 'fog=0.75'
    left, _, depth, _ = _frame(weather)
    air = np.asarray(weather_model(WeatherParams.parse(weather)).atmosphere.airlight_rgb)
    distance_to_air = np.abs(left.astype(np.float32) - air).mean(axis=2)
    near = (depth > 3) & (depth < 12)
    far = (depth > 50) & np.isfinite(depth)
    assert near.sum() > 200 and far.sum() > 50
    assert distance_to_air[near].mean() > 3.0 * distance_to_air[far].mean()


def test_dust_shifts_hue_and_dims() -> None:
    clear = _frame('clear')[0].astype(np.float32)
    dust = _frame('dust=0.5')[0].astype(np.float32)
    shift = lambda img: float((img[..., 0] - img[..., 2]).mean())  # noqa: E731
    assert shift(dust) > shift(clear) + 20.0


@pytest.mark.parametrize('weather,within_1px', [
    (f'rain={FALLING_INTENSITY}', 0.85), (f'snow={FALLING_INTENSITY}', 0.85),
    ('rain=1.0', 0.5), ('snow=1.0', 0.75)])
def test_sgbm_disparity_on_precipitation_agrees_with_depth(weather: str,
                                                           within_1px: float) -> None:
    """The static scene still matches at the catalog intensity; heavy rain degrades it."""
    left, right, depth, _ = _frame(weather, width=320)
    rig = MID
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=5,
                                 P1=8 * 25, P2=32 * 25, uniquenessRatio=10,
                                 mode=cv2.STEREO_SGBM_MODE_HH)
    gl, gr = (cv2.cvtColor(i, cv2.COLOR_RGB2GRAY) for i in (left, right))
    disparity = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    expected = rig.disparity_px(depth)
    grad = cv2.magnitude(cv2.Sobel(gl, cv2.CV_32F, 1, 0), cv2.Sobel(gl, cv2.CV_32F, 0, 1))
    valid = ((disparity > 0.5) & np.isfinite(expected) & (expected > 1.0) & (expected < 60)
             & (grad > 20.0))
    valid[:, :70] = False
    assert valid.sum() > 2000, valid.sum()
    error = np.abs(disparity[valid] - expected[valid])
    assert np.median(error) < 0.5, np.median(error)
    assert np.mean(error < 1.0) > within_1px


def test_particles_are_visible_and_differ_from_clear() -> None:
    clear = _frame('clear', width=320)[0]
    for weather in ('rain=1.0', 'snow=1.0', 'leaves=1.0'):
        img = _frame(weather, width=320)[0]
        changed = np.abs(img.astype(int) - clear.astype(int)).max(axis=2) > 25
        assert changed.mean() > 0.002, (weather, changed.mean())


@pytest.mark.parametrize('weather', ['rain=0.5,road_wetness=0.5', 'snow=0.5,road_snow=0.75',
                                     'leaves=0.5,road_leaves=0.25', 'dust=0.75', 'fog=0.5'])
def test_every_regime_is_bit_identical_on_rerun_and_moves_with_time(weather: str) -> None:
    first = _frame(weather)
    _frame.cache_clear()
    again = _frame(weather)
    for a, b in zip(first, again):
        assert np.array_equal(a, b)
    if weather.split('=')[0] in ('rain', 'snow', 'leaves', 'dust'):
        later = _frame(weather, time_s=1.5)
        assert not np.array_equal(first[0], later[0])


def test_simulator_poses_and_stamps_identical_across_weathers() -> None:
    """Weather changes pixels only: the same world/seed drives the same route in every regime."""
    from vslam_weather_ros.sim.simulator import SimConfig, Simulator

    runs = {}
    for weather in ('clear', 'rain=0.5,road_wetness=1', 'dust=1', 'snow=0.5,road_snow=0.5'):
        config = SimConfig(world='urban', seed=2, weather=WeatherParams.parse(weather),
                           rig=StereoRig.paper(64, 48), max_frames=3)
        with Simulator(config) as sim:
            runs[weather] = [(f.stamp_ns, f.T_ned_body.position.copy(),
                              f.T_ned_body.quat_wxyz.copy(), f.buffers.left_rgb.copy())
                             for f in sim]
    reference = runs.pop('clear')
    for weather, frames in runs.items():
        assert len(frames) == len(reference)
        for (s0, p0, q0, img0), (s1, p1, q1, img1) in zip(reference, frames):
            assert s0 == s1 and np.array_equal(p0, p1) and np.array_equal(q0, q1), weather
            assert not np.array_equal(img0, img1), weather


def test_weather_switched_on_at_run_time_renders_as_if_built_with_it() -> None:
    """The live node's weather change: every world carries the particle skins, so rain, snow
    and dust switched on in a clear simulator draw exactly what a simulator built with them
    draws (same frames, same bytes)."""
    from vslam_weather_ros.sim.simulator import SimConfig, Simulator

    weather = WeatherParams.parse('rain=0.5,snow=0.5,dust=1')
    frames = {}
    for name, built_with in (('switched', WeatherParams()), ('built', weather)):
        config = SimConfig(world='urban', seed=2, weather=built_with,
                           rig=StereoRig.paper(160, 120), max_frames=3)
        with Simulator(config) as sim:
            frames[name] = []
            for frame in sim:
                frames[name].append(frame.buffers.left_rgb.copy())
                if name == 'switched' and frame.index == 0:
                    sim.set_weather(weather)
    assert not np.array_equal(frames['switched'][0], frames['built'][0])  # frame 0 was clear
    for switched, built in zip(frames['switched'][1:], frames['built'][1:]):
        assert np.array_equal(switched, built)


def _backdrop(spec: mujoco.MjSpec) -> None:
    """A dark wall 12 m ahead: streaks and flakes stand out against it."""
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[12.0, 0.0, 0.0],
                            size=[0.1, 30.0, 30.0], rgba=[0.1, 0.1, 0.12, 1.0])


def _with_skins(spec: mujoco.MjSpec) -> None:
    _backdrop(spec)
    add_particle_skins(spec)


@pytest.mark.parametrize('kind', ['rain', 'snow', 'dust'])
def test_a_particle_skin_draws_what_the_geoms_it_replaces_drew(kind: str) -> None:
    """The same particles as skin triangles (every world) and as geoms (a model without skins).

    Without particles the skins change nothing (bit-identical); with them the covered pixels
    and their colour agree (streak quads emulate unlit lines, icosahedra spheres).  Measured
    at 320x240: skins cover 1.02-1.12x the pixels of the geoms, 71-95 % of the union in
    common, mean colour within 0.7 grey levels (streaks) and 5.6 (flakes, shaded at 12
    vertices instead of a 12-slice sphere's).
    """
    plain_model, skin_model = _scene(_backdrop, rig=MID), _scene(_with_skins, rig=MID)
    species = weather_model(WeatherParams(**{kind: 1.0})).particles
    frames = {}
    for name, model in (('geoms', plain_model), ('skins', skin_model)):
        data = _place_rig(model, [0.0, 0.0, 1.5])
        data.time = 0.8
        hook = ParticleHook(species, seed=5, fx_px=MID.fx)
        with StereoRenderer(model, MID) as bare, \
                StereoRenderer(model, MID, scene_hooks=[hook]) as hooked:
            frames[name + '_bare'] = bare.render(data).left_rgb.copy()
            frames[name] = hooked.render(data).left_rgb.copy()
            frames[name + '_count'] = hook.last_count
    assert np.array_equal(frames['geoms_bare'], frames['skins_bare'])
    assert frames['geoms_count'] == frames['skins_count'] > 30
    masks = {}
    for name in ('geoms', 'skins'):
        change = np.abs(frames[name].astype(int) - frames['geoms_bare'].astype(int)).max(axis=2)
        masks[name] = change > 8
    covered = masks['skins'].sum() / masks['geoms'].sum()
    both = masks['skins'] & masks['geoms']
    overlap = both.sum() / (masks['skins'] | masks['geoms']).sum()
    colour = [frames[name][masks[name]].mean(axis=0) for name in ('geoms', 'skins')]
    assert 0.8 < covered < 1.25, covered
    assert overlap > 0.6, overlap
    assert np.abs(colour[0] - colour[1]).max() < 8.0, colour
