"""scripts/render_stages.py: the untextured floor it measures leaves the probe's scene as it was.

``bench_render --stages`` reports how much of the raster is texture sampling by drawing the
culled scene once more with every texture unbound.  That draw must untexture exactly that one
draw: if the textures did not come back, every later stage (and the per-kind draw calls) would
time a different scene than the renderer draws.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.sim import textures as tx
from vslam_weather_ros.sim.render import add_stereo_cameras, yaw_pitch_quat
from vslam_weather_ros.sim.world import apply_visual_settings

_SOURCE = Path(__file__).resolve().parents[1] / 'scripts' / 'render_stages.py'
_SPEC = importlib.util.spec_from_file_location('render_stages', _SOURCE)
render_stages = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(render_stages)
StageProbe = render_stages.StageProbe

RIG = StereoRig.paper(160, 120)


def _textured_wall_model() -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    apply_visual_settings(spec, 100.0)
    spec.visual.global_.offwidth = RIG.width
    spec.visual.global_.offheight = RIG.height
    img = tx.to_uint8(tx.colorize((0.5, 0.5, 0.5), tx.fbm(np.random.default_rng(3), 64,
                                                          beta=0.8), 0.9))
    tex = spec.add_texture(name='noise', type=mujoco.mjtTexture.mjTEXTURE_2D, width=64,
                           height=64, nchannel=3)
    tex.data = img.tobytes()
    mat = spec.add_material(name='noise', texrepeat=[2.0, 2.0], texuniform=True, emission=0.6)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = 'noise'
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 20.0, 20.0],
                            pos=[5.0, 0.0, 1.9], material='noise')
    add_stereo_cameras(spec.worldbody.add_body(name='rig', mocap=True), RIG)
    return spec.compile()


def _drawn(probe: StageProbe) -> np.ndarray:
    probe.read()
    return probe.rgba[..., :3].copy()


def test_untextured_draw_differs_and_textures_come_back() -> None:
    model = _textured_wall_model()
    data = mujoco.MjData(model)
    data.mocap_quat[0] = yaw_pitch_quat(0.0)
    mujoco.mj_forward(model, data)
    probe = StageProbe(model, RIG, far_m=90.0)
    try:
        probe.update(data)
        probe.draw()
        textured = _drawn(probe)
        assert probe.untextured_raster() >= 0.0
        flat = _drawn(probe)
        probe.draw()
        again = _drawn(probe)
    finally:
        probe.close()
    assert textured.std() > 4.0, 'the wall should show its noise texture'
    assert flat.std() < textured.std() / 5, 'the untextured draw still showed the texture'
    np.testing.assert_array_equal(again, textured)
