"""The paper rig at other resolutions: the intrinsics we publish are the ones MuJoCo renders.

MuJoCo draws square pixels from a camera's ``fovy``; a 16:9 rig with fx != fy would put every
point at a pixel other than the one CameraInfo predicts.  Checked by rendering a marker.
"""

from __future__ import annotations

from test.test_render import _place_rig, _scene  # the render tests' minimal scene

import mujoco
import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.frames import R_FLU_OPTICAL
from vslam_weather_ros.sim.render import StereoRenderer


@pytest.mark.parametrize('size', [(800, 600), (400, 300), (640, 360)])
def test_paper_rig_keeps_90_deg_horizontal_fov_with_square_pixels(size: tuple[int, int]
                                                                  ) -> None:
    rig = StereoRig.paper(*size)
    assert rig.fx == rig.fy == size[0] / 2
    assert (rig.cx, rig.cy) == (size[0] / 2, size[1] / 2)
    assert abs(rig.fovx_deg - 90.0) < 1e-9
    assert rig.P('right')[0, 3] == -rig.fx * 0.52


@pytest.mark.render
def test_marker_lands_on_the_predicted_pixel_at_16_by_9() -> None:
    """At 320x180 a marker off the image centre lands where K of ``paper(320, 180)`` says."""
    rig = StereoRig.paper(320, 180)
    p_left = np.array([2.0, -0.8, 6.0])  # left optical frame: right, down, forward
    mount_flu = rig.mount_ned('left') * np.array([1.0, -1.0, -1.0])
    p_world = mount_flu + R_FLU_OPTICAL @ p_left  # rig body at the origin, yaw 0

    def marker(spec: mujoco.MjSpec) -> None:
        spec.add_material(name='red', rgba=[1.0, 0.0, 0.0, 1.0], emission=1.0)
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0],
                                pos=p_world.tolist(), material='red')

    model = _scene(marker, rig=rig)
    with StereoRenderer(model, rig, cull=False) as renderer:
        out = renderer.render(_place_rig(model, np.zeros(3)))
    mask = (out.left_rgb[..., 0] > 120) & (out.left_rgb[..., 1] < 60)
    assert mask.sum() > 5, 'marker not visible'
    rows, cols = np.nonzero(mask)
    u_exp = rig.fx * p_left[0] / p_left[2] + rig.cx
    v_exp = rig.fy * p_left[1] / p_left[2] + rig.cy
    assert abs(cols.mean() + 0.5 - u_exp) < 1.0 and abs(rows.mean() + 0.5 - v_exp) < 1.0, (
        cols.mean() + 0.5, rows.mean() + 0.5, u_exp, v_exp)
