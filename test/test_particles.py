"""ParticleHook: seeded, history-free particle fields and the mjvGeom structured view."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.particle_skins import (add_particle_skins, LAYOUTS, ParticleSkins,
                                                  SKIN_GROUP, unlit_style)
from vslam_weather_ros.sim.particles import BOX_FORWARD_M, GEOM_DTYPE, geom_view, ParticleHook
from vslam_weather_ros.sim.weather_model import particles_for, ParticleSpecies
from vslam_weather_ros.weather import WeatherParams

XML = """<mujoco><worldbody><body name="car" mocap="true" pos="3 1 0">
<camera name="left_camera" pos="0 0.26 1.9" xyaxes="0 -1 0 0 0 1"/>
<camera name="right_camera" pos="0 -0.26 1.9" xyaxes="0 -1 0 0 0 1"/>
</body><geom type="plane" size="10 10 1"/></worldbody></mujoco>"""
ALL = WeatherParams(rain=1.0, snow=1.0, leaves=1.0, dust=1.0)


def _model_data(time_s: float = 0.0, *, skins: bool = False,
                sun: bool = False) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The test rig over a plane; ``skins``: with the worlds' particle skins; ``sun``: with
    the worlds' light (one directional sun with ambient)."""
    spec = mujoco.MjSpec.from_string(XML)
    if sun:
        spec.worldbody.add_light(type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                                 dir=[0.45, 0.35, -0.82], ambient=[0.42, 0.44, 0.48],
                                 diffuse=[0.7, 0.7, 0.7], specular=[0.3, 0.3, 0.3])
    if skins:
        add_particle_skins(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.time = time_s
    mujoco.mj_forward(model, data)
    return model, data


def _update(model: mujoco.MjModel, data: mujoco.MjData, scene: mujoco.MjvScene,
            cam_id: int = 0) -> None:
    """``mjv_updateScene`` for fixed camera ``cam_id``, as the renderer calls it."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cam_id
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, cam,
                           mujoco.mjtCatBit.mjCAT_ALL, scene)


def test_geom_dtype_matches_the_bindings() -> None:
    model, _ = _model_data()
    scene = mujoco.MjvScene(model, maxgeom=8)
    view = geom_view(scene)
    assert view.dtype == GEOM_DTYPE and view.shape == (8,)
    view['pos'][3] = (1.5, -2.0, 3.25)
    view['rgba'][3] = (0.1, 0.2, 0.3, 0.4)
    view['type'][3] = int(mujoco.mjtGeom.mjGEOM_BOX)
    view['camdist'][3] = 7.5
    view['transparent'][3] = 1
    geom = scene.geoms[3]
    assert np.allclose(geom.pos, (1.5, -2.0, 3.25))
    assert np.allclose(geom.rgba, (0.1, 0.2, 0.3, 0.4))
    assert geom.type == mujoco.mjtGeom.mjGEOM_BOX
    assert geom.camdist == pytest.approx(7.5) and geom.transparent == 1


def test_positions_are_a_pure_function_of_seed_and_time() -> None:
    species = particles_for(ALL)
    model, data = _model_data()
    a = ParticleHook(species, seed=9)
    b = ParticleHook(species, seed=9)
    for t in (0.0, 0.5, 1.0):       # a walks through time, b jumps straight to the end
        data.time = t
        first = a.world_particles(data)
    data.time = 1.0
    jumped = b.world_particles(data)
    for (pa, ra), (pb, rb) in zip(first, jumped):
        assert np.array_equal(pa, pb) and np.array_equal(ra, rb)
    other = ParticleHook(species, seed=10).world_particles(data)
    assert not np.array_equal(other[0][0], jumped[0][0])


def test_particles_move_continuously_and_stay_in_the_box() -> None:
    species = particles_for(WeatherParams(snow=1.0))
    model, data = _model_data()
    hook = ParticleHook(species, seed=1)
    data.time = 2.0
    p0 = hook.world_particles(data)[0][0].copy()
    data.time = 2.0 + 1 / 30
    p1 = hook.world_particles(data)[0][0]
    step = np.linalg.norm(p1 - p0, axis=1)
    box = np.asarray(species[0].box_m)
    # All but the few that wrapped around moved by about |v| / 30 (snow: ~1.6 m/s + sway).
    assert np.median(step) < 0.2 and np.mean(step < 0.3) > 0.97
    centre = hook.box_centre(data)
    assert np.all(np.abs(p1 - centre) <= box / 2 + 1e-9)
    cams = data.cam_xpos.mean(axis=0)
    assert np.linalg.norm(centre[:2] - cams[:2]) == pytest.approx(BOX_FORWARD_M)


def test_each_camera_gets_only_its_visible_particles_appended() -> None:
    model, data = _model_data(1.0)
    hook = ParticleHook(particles_for(ALL), seed=2)
    scene = mujoco.MjvScene(model, maxgeom=5000)
    counts = []
    for cam_id, name in enumerate(('left_camera', 'right_camera')):
        _update(model, data, scene, cam_id)
        before = scene.ngeom
        hook.add_geoms(scene, name, data)
        added = geom_view(scene)[before:scene.ngeom]
        counts.append(len(added))
        assert len(added) > 100
        # Every added geom is in front of this camera (camera looks along -z of cam_xmat).
        rel = added['pos'] - data.cam_xpos[cam_id]
        forward = -data.cam_xmat[cam_id].reshape(3, 3)[:, 2]
        assert np.all(rel @ forward > 0)
        assert set(np.unique(added['category'])) == {int(mujoco.mjtCatBit.mjCAT_DECOR)}
    total = sum(sp.count for sp in particles_for(ALL))
    assert max(counts) < total  # frustum culling did something
    with pytest.raises(SceneError, match='no camera'):
        ParticleHook(particles_for(ALL), seed=2, camera_names=('nope',)).add_geoms(
            scene, 'nope', data)


def test_full_scene_drops_farthest_not_crashes() -> None:
    model, data = _model_data(0.5)
    sp = ParticleSpecies(kind='snow', count=400, box_m=(6.0, 6.0, 4.0), size_m=(0.01,) * 3,
                         velocity_mps=(0.0, 0.0, -1.0))
    hook = ParticleHook([sp], seed=0)
    scene = mujoco.MjvScene(model, maxgeom=20)
    scene.ngeom = 0
    hook.add_geoms(scene, 'left_camera', data)
    assert scene.ngeom == 20 and hook.dropped > 0


def test_rain_lines_are_centred_on_the_drop_with_projected_width() -> None:
    model, data = _model_data(0.7)
    species = particles_for(WeatherParams(rain=1.0))
    hook = ParticleHook(species, seed=4, fx_px=400.0)
    scene = mujoco.MjvScene(model, maxgeom=3000)
    scene.ngeom = 0
    hook.add_geoms(scene, 'left_camera', data)
    added = geom_view(scene)[:scene.ngeom]
    assert set(np.unique(added['type'])) == {int(mujoco.mjtGeom.mjGEOM_LINE)}
    half_len = species[0].size_m[2]
    assert np.allclose(added['size'][:, 2], 2 * half_len)
    # A line runs from pos along its z axis: its middle is a drop of this frame.
    axis = added['mat'].reshape(-1, 3, 3)[:, :, 2]
    middle = added['pos'] + axis * half_len
    drops = hook.world_particles(data)[0][0]
    nearest = np.min(np.linalg.norm(middle[:, None, :] - drops[None, :, :], axis=2), axis=1)
    assert nearest.max() < 1e-4
    # Width: projected drop width in pixels, 1..5 px; nearer drops are wider.
    width = added['size'][:, 0]
    assert width.min() >= 1.0 and width.max() <= 5.0
    depth = added['camdist']
    assert width[np.argmin(depth)] >= width[np.argmax(depth)]


def test_particle_skins_are_hidden_until_filled() -> None:
    model, data = _model_data(skins=True)
    plain, plain_data = _model_data()
    assert ParticleSkins.of(plain) is None
    skins = ParticleSkins.of(model)
    assert skins is not None and len(skins.ids) == sum(lay.bins for lay in LAYOUTS.values())
    assert set(model.skin_group) == {SKIN_GROUP}
    scene, plain_scene = mujoco.MjvScene(model, maxgeom=50), mujoco.MjvScene(plain, maxgeom=50)
    _update(model, data, scene)
    _update(plain, plain_data, plain_scene)
    assert scene.ngeom == plain_scene.ngeom  # no skin geom: a clear frame draws what it did


def test_rain_snow_dust_fill_skins_and_leaves_stay_geoms() -> None:
    """Same visible particles either way; one skin geom per filled skin instead of one each."""
    counts, scenes = {}, {}
    for name, (model, data) in (('geoms', _model_data(1.0)),
                                ('skins', _model_data(1.0, skins=True))):
        hook = ParticleHook(particles_for(ALL), seed=2)
        scene = mujoco.MjvScene(model, maxgeom=5000)
        _update(model, data, scene)
        before = scene.ngeom
        hook.add_geoms(scene, 'left_camera', data)
        counts[name] = hook.last_count
        scenes[name] = (model, scene, geom_view(scene)[before:scene.ngeom].copy())
    assert counts['geoms'] == counts['skins'] > 300
    model, scene, added = scenes['skins']
    types = added['type']
    skin_geoms = added[types == int(mujoco.mjtGeom.mjGEOM_SKIN)]
    leaves = scenes['geoms'][2]['type'] == int(mujoco.mjtGeom.mjGEOM_BOX)
    assert np.sum(types == int(mujoco.mjtGeom.mjGEOM_BOX)) == np.sum(leaves) > 0
    assert set(np.unique(types)) == {int(mujoco.mjtGeom.mjGEOM_SKIN),
                                     int(mujoco.mjtGeom.mjGEOM_BOX)}
    assert 3 <= len(skin_geoms) <= len(ParticleSkins(model).ids)
    drawn_in_skins = 0
    for geom in skin_geoms:
        kind = model.skin(int(geom['objid'])).name.split('_')[1]
        per = LAYOUTS[kind].verts_per_particle
        assert scene.skinvertnum[geom['objid']] % per == 0
        assert scene.skinfacenum[geom['objid']] == (scene.skinvertnum[geom['objid']] // per
                                                    * LAYOUTS[kind].faces.shape[0])
        drawn_in_skins += scene.skinvertnum[geom['objid']] // per
    assert drawn_in_skins + np.sum(leaves) == counts['skins']


def test_rain_quads_face_the_camera_centred_on_drops_with_line_width() -> None:
    model, data = _model_data(0.7, skins=True)
    species = particles_for(WeatherParams(rain=1.0))
    hook = ParticleHook(species, seed=4, fx_px=400.0)
    scene = mujoco.MjvScene(model, maxgeom=100)
    _update(model, data, scene)
    hook.add_geoms(scene, 'left_camera', data)
    skins = ParticleSkins(model)
    cam = data.cam_xpos[0]
    drops = hook.world_particles(data)[0][0]
    quads = []
    for index in range(LAYOUTS['rain'].bins):
        skin_id = skins.ids[('rain', index)]
        start, count = 3 * model.skin_vertadr[skin_id], scene.skinvertnum[skin_id]
        quads.append(scene.skinvert[start:start + 3 * count].reshape(-1, 4, 3))
    quads = np.concatenate(quads)
    assert len(quads) == hook.last_count > 100
    centre = quads.mean(axis=1)
    nearest = np.min(np.linalg.norm(centre[:, None, :] - drops[None, :, :], axis=2), axis=1)
    assert nearest.max() < 1e-4
    facing = np.cross(quads[:, 1] - quads[:, 0], quads[:, 2] - quads[:, 0])
    assert np.all(np.einsum('ij,ij->i', facing, cam - centre) > 0)  # counter-clockwise on screen
    length = np.linalg.norm(quads[:, 1] - quads[:, 0], axis=1)
    assert np.allclose(length, 2 * species[0].size_m[2], rtol=1e-5)
    depth = -(centre - cam) @ data.cam_xmat[0].reshape(3, 3)[:, 2]
    width_px = np.linalg.norm(quads[:, 3] - quads[:, 0], axis=1) * 400.0 / depth
    assert np.allclose(width_px, np.round(width_px), atol=1e-3)  # whole pixels, as GL lines
    assert width_px.min() >= 1.0 - 1e-3 and width_px.max() <= 5.0 + 1e-3


def test_unlit_style_gives_the_line_colour_back_through_the_lights() -> None:
    model, data = _model_data(skins=True, sun=True)
    scene = mujoco.MjvScene(model, maxgeom=50)
    _update(model, data, scene)
    rgba = np.array([0.82, 0.84, 0.88, 0.4], np.float32)
    style, normal = unlit_style(rgba[None, :], scene)
    ambient = np.sum([scene.lights[i].ambient for i in range(scene.nlight)], axis=0)
    assert ambient[0] >= 0.42  # the sun's ambient is in (the headlight adds its own)
    lit = style.emission * style.rgba[0, :3] + style.rgba[0, :3] * ambient
    assert np.allclose(lit, rgba[:3], atol=1e-6) and style.rgba[0, 3] == rgba[3]
    assert style.specular == 0.0
    for i in range(scene.nlight):  # no diffuse light reaches the front of the quad
        assert float(np.dot(normal, -np.asarray(scene.lights[i].dir))) <= 0.0
