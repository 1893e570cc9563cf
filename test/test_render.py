"""StereoRenderer: metric depth, pinhole intrinsics, stereo geometry, hooks, determinism.

Every test renders for real (MuJoCo on EGL/Mesa, CPU) in small scenes built here, with the
paper's rig scaled down to 320x240 (fx = 160, same field of view, same 0.52 m baseline).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import mujoco
import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import R_FLU_OPTICAL
from vslam_weather_ros.sim import textures as tx
from vslam_weather_ros.sim.render import (add_stereo_cameras, StereoFrameBuffers,
                                          StereoRenderer, yaw_pitch_quat)
from vslam_weather_ros.sim.world import apply_visual_settings

RIG = StereoRig.paper(320, 240)


def _scene(add_content, *, extent_m: float = 200.0, rig: StereoRig = RIG) -> mujoco.MjModel:
    """A test world: visual settings of the real worlds, a mocap rig body, ``add_content``."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    apply_visual_settings(spec, extent_m)
    spec.visual.global_.offwidth = rig.width
    spec.visual.global_.offheight = rig.height
    add_content(spec)
    body = spec.worldbody.add_body(name='rig', mocap=True)
    add_stereo_cameras(body, rig)
    return spec.compile()


def _textured(spec: mujoco.MjSpec, name: str, seed: int, texel_m: float) -> str:
    """A high-contrast noise material, ``texel_m`` metres per texel (for stereo matching)."""
    rng = np.random.default_rng(seed)
    img = tx.to_uint8(tx.colorize((0.5, 0.5, 0.5), tx.fbm(rng, 256, beta=0.8), 0.9))
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=256,
                           height=256, nchannel=3)
    tex.data = img.tobytes()
    mat = spec.add_material(name=name, texrepeat=[1.0 / (256 * texel_m)] * 2, texuniform=True,
                            emission=0.6)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    return name


def _place_rig(model: mujoco.MjModel, pos_flu, yaw: float = 0.0,
               pitch: float = 0.0) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.mocap_pos[0] = pos_flu
    data.mocap_quat[0] = yaw_pitch_quat(yaw, pitch)
    mujoco.mj_forward(model, data)
    return data


def _optical_to_body(camera: str, p_optical: np.ndarray, rig: StereoRig = RIG) -> np.ndarray:
    """A point in a camera's optical frame -> the rig body (FLU) frame."""
    mount_ned = rig.mount_ned(camera)
    mount_flu = mount_ned * np.array([1.0, -1.0, -1.0])
    return mount_flu + R_FLU_OPTICAL @ p_optical


@pytest.mark.parametrize('distance_m', [0.8, 4.0, 25.0, 140.0, 700.0])
def test_depth_is_planar_metres_against_a_wall(distance_m: float) -> None:
    """A wall perpendicular to the optical axis: every pixel's planar depth is its distance."""
    def wall(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 1500.0, 1500.0],
                                pos=[distance_m + 0.05, 0.0, 1.9], rgba=[0.6, 0.6, 0.6, 1.0])

    model = _scene(wall, extent_m=600.0)
    data = _place_rig(model, [0.0, 0.0, 0.0])
    with StereoRenderer(model, RIG) as renderer:
        out = renderer.render(data)
    for depth in (out.left_depth_m, out.right_depth_m):
        assert depth.dtype == np.float32 and depth.shape == (240, 320)
        assert np.all(np.isfinite(depth))
        np.testing.assert_allclose(depth, distance_m, rtol=2e-3, atol=2e-3)


def test_sky_is_infinite_and_range_conversion_is_documented() -> None:
    """Looking up at an empty sky gives +inf depth everywhere; a floor below stays finite."""
    def floor(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 1.0],
                                rgba=[0.5, 0.5, 0.5, 1.0])

    model = _scene(floor)
    with StereoRenderer(model, RIG) as renderer:
        up = renderer.render(_place_rig(model, [0.0, 0.0, 0.0], pitch=-1.2))
        level = renderer.render(_place_rig(model, [0.0, 0.0, 0.0]))
    assert np.isinf(up.left_depth_m).all() and np.isinf(up.right_depth_m).all()
    # Level view: top half sky (inf), bottom rows the floor at z = h / tan(angle below axis).
    assert np.isinf(level.left_depth_m[:100]).all()
    v = 230
    expected = 1.9 * RIG.fy / (v + 0.5 - RIG.cy)
    np.testing.assert_allclose(level.left_depth_m[v, 100:220], expected, rtol=5e-3)


def test_marker_projects_to_pinhole_pixel_in_both_cameras() -> None:
    """A small emissive sphere at a known optical-frame point lands where K predicts (< 1 px);
    in the right camera it is shifted by fx * B / Z, which checks the baseline too."""
    p_left = np.array([1.1, -0.6, 7.0])  # optical frame of the left camera: right, down, fwd
    p_body = _optical_to_body('left', p_left)
    yaw = 0.3
    rig_pos = np.array([3.0, -2.0, 0.5])
    c, s = np.cos(yaw), np.sin(yaw)
    p_world = rig_pos + np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ p_body

    def marker(spec: mujoco.MjSpec) -> None:
        spec.add_material(name='red', rgba=[1.0, 0.0, 0.0, 1.0], emission=1.0)
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.12, 0, 0],
                                pos=p_world.tolist(), material='red')

    model = _scene(marker)
    with StereoRenderer(model, RIG, cull=False) as renderer:
        out = renderer.render(_place_rig(model, rig_pos, yaw=yaw))
    for camera, rgb in (('left', out.left_rgb), ('right', out.right_rgb)):
        mask = (rgb[..., 0] > 120) & (rgb[..., 1] < 60)
        assert mask.sum() > 10, f'marker not visible in {camera}'
        rows, cols = np.nonzero(mask)
        u_obs, v_obs = cols.mean() + 0.5, rows.mean() + 0.5
        tx_m = 0.0 if camera == 'left' else -RIG.baseline_m
        u_exp = RIG.fx * (p_left[0] + tx_m) / p_left[2] + RIG.cx
        v_exp = RIG.fy * p_left[1] / p_left[2] + RIG.cy
        assert abs(u_obs - u_exp) < 1.0 and abs(v_obs - v_exp) < 1.0, (
            camera, u_obs, v_obs, u_exp, v_exp)


def _stereo_scene(spec: mujoco.MjSpec) -> None:
    floor = _textured(spec, 'floor', 1, 0.02)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[60.0, 60.0, 1.0],
                            material=floor)
    for i, (x, y, half) in enumerate([(5.0, 1.2, 0.8), (8.0, -1.5, 1.2), (13.0, 2.5, 2.0),
                                      (20.0, -4.0, 3.0), (30.0, 0.0, 6.0)]):
        mat = _textured(spec, f'box{i}', 10 + i, 0.004 * x)
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, half],
                                pos=[x, y, half], quat=yaw_pitch_quat(0.4 * i).tolist(),
                                material=mat)


def test_sgbm_disparity_matches_depth() -> None:
    """OpenCV SGBM on a rendered pair agrees with fx * B / depth (median error < 0.5 px)."""
    model = _scene(_stereo_scene)
    with StereoRenderer(model, RIG) as renderer:
        out = renderer.render(_place_rig(model, [0.0, 0.0, 0.0]))
    left = cv2.cvtColor(out.left_rgb, cv2.COLOR_RGB2GRAY)
    right = cv2.cvtColor(out.right_rgb, cv2.COLOR_RGB2GRAY)
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=5,
                                 P1=8 * 25, P2=32 * 25, uniquenessRatio=10,
                                 mode=cv2.STEREO_SGBM_MODE_HH)
    disparity = sgbm.compute(left, right).astype(np.float32) / 16.0
    expected = RIG.disparity_px(out.left_depth_m)
    grad = cv2.magnitude(cv2.Sobel(left, cv2.CV_32F, 1, 0), cv2.Sobel(left, cv2.CV_32F, 0, 1))
    valid = ((disparity > 0.5) & np.isfinite(expected) & (expected > 1.0) & (expected < 60)
             & (grad > 20.0))
    valid[:, :70] = False  # no match possible left of the disparity range
    assert valid.sum() > 5000, f'too few textured valid pixels ({valid.sum()})'
    error = np.abs(disparity[valid] - expected[valid])
    assert np.median(error) < 0.5, f'median |d_sgbm - fx B / z| = {np.median(error):.3f} px'
    assert np.mean(error < 1.0) > 0.8


def test_render_is_deterministic_and_reuses_buffers() -> None:
    model = _scene(_stereo_scene)
    data = _place_rig(model, [1.0, 0.5, 0.0], yaw=0.1)
    with StereoRenderer(model, RIG) as renderer:
        first = renderer.render(data)
        buffers = StereoFrameBuffers.allocate(RIG.width, RIG.height)
        ids = [id(a) for a in (buffers.left_rgb, buffers.left_depth_m)]
        second = renderer.render(data, buffers)
        assert second is buffers and [id(second.left_rgb), id(second.left_depth_m)] == ids
    with StereoRenderer(model, RIG) as fresh:
        third = fresh.render(data)
    for other in (second, third):
        assert np.array_equal(first.left_rgb, other.left_rgb)
        assert np.array_equal(first.right_rgb, other.right_rgb)
        assert np.array_equal(first.left_depth_m, other.left_depth_m)
    assert not np.array_equal(first.left_rgb, first.right_rgb)  # two distinct viewpoints


def test_colour_read_as_rgba_is_what_mjr_readpixels_reads_as_rgb() -> None:
    """The renderer reads colour as RGBA (0.25 against 0.88 ms a camera at 800x600)."""
    model = _scene(_stereo_scene)
    with StereoRenderer(model, RIG) as renderer:
        out = renderer.render(_place_rig(model, [1.0, 0.5, 0.0], yaw=0.1))
        rgb = np.zeros((RIG.height, RIG.width, 3), np.uint8)  # the right camera, drawn last
        mujoco.mjr_readPixels(rgb, None, mujoco.MjrRect(0, 0, RIG.width, RIG.height),
                              renderer._ctx)
    ground = np.isfinite(out.right_depth_m)  # the sky is painted after the readback
    assert ground.mean() > 0.3
    assert np.array_equal(out.right_rgb[ground], rgb[::-1][ground])


def test_closing_one_renderer_leaves_another_intact() -> None:
    model = _scene(_stereo_scene)
    data = _place_rig(model, [1.0, 0.5, 0.0], yaw=0.1)
    older = StereoRenderer(model, RIG)
    with StereoRenderer(model, RIG) as newer:
        before = newer.render(data).left_rgb.copy()
        older.close()  # frees its MjrContext while the newer context is current
        after = newer.render(data).left_rgb
        assert np.array_equal(before, after), 'closing a renderer broke another one'


class _MarkerHook:
    """Scene hook adding one emissive green sphere 6 m ahead of the rig, seen by both."""

    def __init__(self) -> None:
        self.cameras: list[str] = []

    def add_geoms(self, scene: mujoco.MjvScene, camera: str, data: mujoco.MjData) -> None:
        self.cameras.append(camera)
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.3, 0, 0]),
                            np.array([6.0, 0.0, 1.9]), np.eye(3).ravel(),
                            np.array([0.0, 1.0, 0.0, 1.0], np.float32))
        geom.emission = 1.0
        scene.ngeom += 1


class _DarkenHook:
    def __init__(self) -> None:
        self.seen: list[tuple[str, float]] = []

    def apply(self, rgb: np.ndarray, depth_m: np.ndarray, camera: str) -> None:
        self.seen.append((camera, float(np.nanmin(depth_m))))
        rgb[depth_m > 7.0] //= 2


def test_hooks_run_per_camera_in_order() -> None:
    def floor(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 1.0],
                                rgba=[0.5, 0.5, 0.5, 1.0])

    model = _scene(floor)
    data = _place_rig(model, [0.0, 0.0, 0.0])
    with StereoRenderer(model, RIG) as plain:
        base = plain.render(data)
    scene_hook, image_hook = _MarkerHook(), _DarkenHook()
    with StereoRenderer(model, RIG, scene_hooks=[scene_hook], image_hooks=[image_hook]) as r:
        out = r.render(data)
    assert scene_hook.cameras == ['left_camera', 'right_camera']
    assert [c for c, _ in image_hook.seen] == ['left_camera', 'right_camera']
    for rgb, depth in ((out.left_rgb, out.left_depth_m), (out.right_rgb, out.right_depth_m)):
        green = (rgb[..., 1] > 200) & (rgb[..., 0] < 50)
        assert green.sum() > 50
        # The opaque hook geom writes depth: ~5.7 m at the sphere's front.
        assert 5.5 < float(depth[green].min()) < 6.0
    sky = np.isinf(out.left_depth_m)
    assert np.array_equal(out.left_rgb[sky], base.left_rgb[sky] // 2)


def test_missing_camera_and_fov_mismatch_are_scene_errors() -> None:
    model = _scene(lambda spec: None)
    with pytest.raises(SceneError, match="camera 'nope' not in the model"):
        StereoRenderer(model, RIG, cameras=('left_camera', 'nope'))
    with pytest.raises(SceneError, match='fovy'):
        StereoRenderer(model, StereoRig(width=320, height=240, fx=200.0, fy=200.0, cx=160.0,
                                        cy=120.0))


def test_non_square_pixels_are_refused() -> None:
    model = _scene(_stereo_scene)
    with pytest.raises(SceneError, match=r'fx=\S+ != fy=300; MuJoCo renders square pixels'):
        StereoRenderer(model, replace(RIG, fy=300.0))


def test_offscreen_buffer_grows_when_too_small() -> None:
    spec = mujoco.MjSpec()
    apply_visual_settings(spec, 100.0)
    rig = StereoRig.paper(800, 600)
    add_stereo_cameras(spec.worldbody.add_body(name='rig', mocap=True), rig)
    model = spec.compile()
    assert model.vis.global_.offwidth < 800  # MuJoCo's default is 640 x 480
    with StereoRenderer(model, rig) as renderer:
        out = renderer.render(_place_rig(model, [0.0, 0.0, 0.0]))
    assert out.left_rgb.shape == (600, 800, 3)


def test_sky_painter_follows_elevation_under_roll_and_pitch() -> None:
    """The numpy sky equals the colour table at each pixel's exact elevation (any attitude)."""
    from vslam_weather_ros.frames import quat_to_matrix
    from vslam_weather_ros.sim.render import SkyPainter

    painter = SkyPainter(RIG, (0.2, 0.4, 0.9), (0.9, 0.9, 0.85))
    rgb = np.zeros((RIG.height, RIG.width, 3), np.uint8)
    mask = np.ones((RIG.height, RIG.width), bool)
    mask[:, :10] = False
    rng = np.random.default_rng(4)
    for roll, pitch in ((0.0, 0.0), (0.4, -0.3), (-0.7, 0.5)):
        q_roll = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
        body = quat_to_matrix(yaw_pitch_quat(0.2, pitch)) @ quat_to_matrix(q_roll)
        from vslam_weather_ros.sim.render import R_FLU_MJCAM
        cam_xmat = body @ R_FLU_MJCAM
        rgb[:] = 0
        painter.paint(rgb, mask, cam_xmat)
        assert (rgb[:, :10] == 0).all()
        for v, u in zip(rng.integers(0, RIG.height, 200), rng.integers(10, RIG.width, 200)):
            ray_mj = np.array([(u + 0.5 - RIG.cx) / RIG.fx, -(v + 0.5 - RIG.cy) / RIG.fy, -1.0])
            sine = (cam_xmat @ ray_mj)[2] / np.linalg.norm(ray_mj)
            expected = painter.lut[int(np.clip((sine + 1) * 127.5, 0, 255))].astype(int)
            # Bilinear on an 8 px grid: a few levels off where the gradient is steepest.
            assert np.abs(rgb[v, u].astype(int) - expected).max() <= 8, (roll, pitch, u, v)
    # Up is bluer than the horizon.
    level = np.zeros_like(rgb)
    painter.paint(level, np.ones_like(mask), quat_to_matrix(yaw_pitch_quat(0.0)) @ R_FLU_MJCAM)
    assert level[0, 160, 2] > level[119, 160, 2] and level[0, 160, 0] < level[119, 160, 0]


def test_sky_gradient_can_be_recoloured() -> None:
    """World models carry the sky gradient; weather can swap it (overcast) per renderer."""
    from vslam_weather_ros.sim.render import SKY_NUMERIC

    def floor(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 1.0],
                                rgba=[0.5, 0.5, 0.5, 1.0])

    model = _scene(floor)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SKY_NUMERIC) >= 0
    data = _place_rig(model, [0.0, 0.0, 0.0])
    with StereoRenderer(model, RIG) as renderer:
        blue = renderer.render(data).left_rgb.copy()
        renderer.set_sky_gradient((0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
        grey = renderer.render(data).left_rgb
    assert blue[5, 160, 2] > blue[5, 160, 0] + 40      # clear: blue zenith
    assert np.abs(grey[:60].astype(int) - 128).max() <= 1
    assert np.array_equal(blue[200:], grey[200:])       # the floor is untouched
