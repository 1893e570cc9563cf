"""Where a sequence was rendered: GL renderer and CPU, recorded without disturbing a render."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from vslam_weather_ros import render_host
from vslam_weather_ros.render_host import cpu_facts, current_render_host, RenderHost

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC
flags\t\t: fpu sse2 sse4_1 sse4_2 avx fma avx2 hypervisor

processor\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse2 sse4_1 sse4_2 avx fma avx2 hypervisor
"""


def test_cpu_facts_name_the_simd_that_decides_llvmpipe_code(tmp_path: Path) -> None:
    info = tmp_path / 'cpuinfo'
    info.write_text(CPUINFO)
    model, simd, digest = cpu_facts(info)
    assert model == 'AMD EPYC' and simd == 'sse4_1 sse4_2 avx avx2 fma' and len(digest) == 12
    info.write_text(CPUINFO.replace('avx2', 'avx2 avx512f'))
    assert cpu_facts(info)[1].endswith('avx512f') and cpu_facts(info)[2] != digest
    assert cpu_facts(tmp_path / 'missing') == ('', '', '')


def test_differences_skip_what_one_side_did_not_record() -> None:
    here = RenderHost('llvmpipe (LLVM 15.0.6, 256 bits)', '4.5 Mesa 22.3.6', 'AMD EPYC',
                      'avx2 fma', 'aaa')
    there = RenderHost('llvmpipe (LLVM 15.0.6, 512 bits)', '', 'AMD EPYC', 'avx2 fma avx512f',
                       'bbb')
    assert here.differences(there) == [
        'gl_renderer: llvmpipe (LLVM 15.0.6, 256 bits) vs llvmpipe (LLVM 15.0.6, 512 bits)',
        'cpu_simd: avx2 fma vs avx2 fma avx512f', 'cpu_flags: aaa vs bbb']
    assert RenderHost.from_mapping({**here.as_dict(), 'later_field': 1}) == here
    assert here.differences(RenderHost()) == []


@pytest.mark.render
def test_asking_leaves_the_callers_rendering_context_current() -> None:
    """The query makes its own context current in another thread: a caller that made its GL
    context current once (the low-level API our renderer uses) draws the same pixels after
    it.  Asked in the caller's thread, the second draw came out black."""
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><camera name="eye" pos="0 -6 2" xyaxes="1 0 0 0 0.3 1"/>'
        '<geom type="box" size="1 1 1" rgba="0.8 0.2 0.2 1"/></worldbody></mujoco>')
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    gl = mujoco.GLContext(64, 48)
    gl.make_current()
    try:
        ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx)
        scene, cam = mujoco.MjvScene(model, 100), mujoco.MjvCamera()
        cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, 0
        mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, cam,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        viewport = mujoco.MjrRect(0, 0, 64, 48)

        def draw() -> np.ndarray:
            mujoco.mjr_render(viewport, scene, ctx)
            rgb = np.zeros((48, 64, 3), np.uint8)
            mujoco.mjr_readPixels(rgb, None, viewport, ctx)
            return rgb

        before = draw()
        render_host.current_render_host.cache_clear()
        host = current_render_host()
        after = draw()
        ctx.free()
    finally:
        gl.free()
    assert host.gl_renderer and not host.gl_renderer.startswith('unknown'), host
    assert before.std() > 0 and np.array_equal(before, after)
