"""Where one camera's render CPU goes on llvmpipe: ``scripts/bench_render --stages``.

``StereoRenderer`` times a camera as one "draw + readback" stage, which hides the split that
decides what could still be cut (issue 11): ``mjr_render`` returns once the calling thread has
issued the draw calls, and on llvmpipe that thread also runs the vertex stage of every
triangle; the rasteriser threads shade the fragments until ``mjr_finish``; the readback
copies the finished buffers.  This module rebuilds the renderer's scene (same culling, level
of detail and draw order, :class:`~vslam_weather_ros.sim.culling.FrustumCuller`) on its own
MuJoCo context, so it needs nothing private of the renderer, and times those stages apart.

It also renders each kind of geom alone (the culled scene filtered to one mesh family or
primitive type) for the draw-call CPU per kind, and counts the fragments that pass the depth
test (an OpenGL occlusion query, when ``libOpenGL`` can be loaded) per covered pixel: the
overdraw that is shaded despite the front-to-back order.  Process CPU time throughout, as in
``StageTimes``: on a shared machine it is steadier than wall time.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import re
import statistics
import time
from typing import Callable, Sequence

import mujoco
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.sim.culling import (FrustumCuller, GROUND_GROUP, lod_ranges,
                                           scene_geom_view)
from vslam_weather_ros.sim.render import read_rgba

GL_SAMPLES_PASSED = 0x8914
GL_QUERY_RESULT = 0x8866
#: Parts of a mesh name that number blocks, variants and levels of detail, not kinds.
_INDEX = re.compile(r'-?\d+|v\d+|lod\d+')


def _load_gl() -> ctypes.CDLL | None:
    """The process's OpenGL entry points (GLVND), or None: the overdraw column is then left out."""
    for name in ('libOpenGL.so.0', ctypes.util.find_library('OpenGL'), 'libGL.so.1'):
        if not name:
            continue
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    return None


def geom_kind(model: mujoco.MjModel, geom_id: int) -> str:
    """A family name for a model geom: mesh name up to its block index, or the primitive type."""
    kind = mujoco.mjtGeom(model.geom_type[geom_id]).name.removeprefix('mjGEOM_').lower()
    if kind != 'mesh':
        return kind
    parts = model.mesh(model.geom_dataid[geom_id]).name.split('_')
    head = [p for p in parts if p and not _INDEX.fullmatch(p)]
    return 'mesh:' + '_'.join(head[:2])


class StageProbe:
    """One camera's MuJoCo scene and context, timed stage by stage."""

    def __init__(self, model: mujoco.MjModel, rig: StereoRig, far_m: float) -> None:
        self.model = model
        self._gl_ctx = mujoco.GLContext(rig.width, rig.height)
        self._gl_ctx.make_current()
        self.ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.ctx)
        self.ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self.rect = mujoco.MjrRect(0, 0, rig.width, rig.height)
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 100)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0  # the renderer paints its sky
        self.option = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, 'left_camera')
        self.culler = FrustumCuller(self.scene, width=rig.width, height=rig.height, fx=rig.fx,
                                    fy=rig.fy, far_m=far_m, lod=lod_ranges(model),
                                    draw_last=model.geom_group == GROUND_GROUP)
        self.geoms, self.raw = scene_geom_view(self.scene)
        self.rgba = np.zeros((rig.height, rig.width, 4), np.uint8)
        self.rgb = np.zeros((rig.height, rig.width, 3), np.uint8)
        self.depth = np.zeros((rig.height, rig.width), np.float32)
        self.gl = _load_gl()
        self._query = ctypes.c_uint(0)
        if self.gl is not None:
            self.gl.glGenQueries(1, ctypes.byref(self._query))

    def update(self, data: mujoco.MjData) -> float:
        """Scene update + culling for the left camera; returns its CPU ms."""
        self._gl_ctx.make_current()
        c0 = time.process_time()
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        cid = self.cam.fixedcamid
        self.culler.cull(data.cam_xpos[cid], data.cam_xmat[cid].reshape(3, 3))
        return 1000.0 * (time.process_time() - c0)

    def draw(self, count_fragments: bool = False) -> tuple[float, float, int]:
        """(draw-call CPU ms, rasterisation CPU ms, fragments passed or -1) of the scene."""
        gl = self.gl if count_fragments else None
        if gl is not None:
            gl.glBeginQuery(GL_SAMPLES_PASSED, self._query.value)
        c0 = time.process_time()
        mujoco.mjr_render(self.rect, self.scene, self.ctx)
        c1 = time.process_time()
        mujoco.mjr_finish()
        c2 = time.process_time()
        passed = -1
        if gl is not None:
            gl.glEndQuery(GL_SAMPLES_PASSED)
            result = ctypes.c_uint(0)
            gl.glGetQueryObjectuiv(self._query.value, GL_QUERY_RESULT, ctypes.byref(result))
            passed = int(result.value)
        return 1000.0 * (c1 - c0), 1000.0 * (c2 - c1), passed

    def read(self) -> float:
        """Depth + colour readback CPU ms, read as the renderer reads them."""
        c0 = time.process_time()
        mujoco.mjr_readPixels(None, self.depth, self.rect, self.ctx)
        read_rgba(self.rgba)
        return 1000.0 * (time.process_time() - c0)

    def colour_both_ways(self) -> tuple[float, float, bool]:
        """(RGBA ``glReadPixels`` ms, RGB ``mjr_readPixels`` ms, same pixels) of the colour.

        The renderer reads RGBA since world 24965f6e; RGB is what ``mjr_readPixels`` asks
        llvmpipe for, the ceiling this one is measured against.
        """
        c0 = time.process_time()
        read_rgba(self.rgba)
        c1 = time.process_time()
        mujoco.mjr_readPixels(self.rgb, None, self.rect, self.ctx)
        c2 = time.process_time()
        same = bool(np.array_equal(self.rgba[..., :3], self.rgb))
        return 1000.0 * (c1 - c0), 1000.0 * (c2 - c1), same

    def untextured_raster(self) -> float:
        """Rasterisation CPU ms of the culled scene with every texture unbound (then restored).

        Why: on llvmpipe the fragments' texture sampling is what separates the scene from its
        flat-shaded floor, and that floor is what no geometry merge or culling can go below.
        MuJoCo takes a geom's texture from its scene entry (``texid``, set by
        ``mjv_updateScene``) or else from the context's copy of ``mat_texid``; clearing both
        untextures this probe's next draw only.
        """
        geoms = [self.scene.geoms[i] for i in range(self.scene.ngeom)]
        texids = [g.texid for g in geoms]
        saved = np.array(self.ctx.mat_texid, copy=True)
        self.ctx.mat_texid[:] = -1
        for geom in geoms:
            geom.texid = -1
        try:
            _, raster_ms, _ = self.draw()
        finally:
            self.ctx.mat_texid[:] = saved
            for geom, texid in zip(geoms, texids):
                geom.texid = texid
        return raster_ms

    def kinds(self) -> np.ndarray:
        """Kind name of each geom in the culled scene (``'other'`` for decor geoms)."""
        n = self.scene.ngeom
        model_geom = int(mujoco.mjtObj.mjOBJ_GEOM)
        return np.array([geom_kind(self.model, int(o)) if t == model_geom else 'other'
                         for o, t in zip(self.geoms['objid'][:n], self.geoms['objtype'][:n])])

    def draw_only(self, keep: np.ndarray) -> float:
        """Draw-call CPU ms of the culled scene restricted to ``keep`` (then restored)."""
        n = self.scene.ngeom
        saved = self.raw[:n].copy()
        idx = np.flatnonzero(keep)
        self.raw[:idx.size] = saved[idx]
        self.scene.ngeom = idx.size
        call_ms, _, _ = self.draw()
        self.raw[:n] = saved
        self.scene.ngeom = n
        return call_ms

    def close(self) -> None:
        self._gl_ctx.make_current()
        self.ctx.free()
        self._gl_ctx.free()


def print_stages(world: str, model: mujoco.MjModel, data: mujoco.MjData, rig: StereoRig,
                 poses: Sequence, place: Callable, repeats: int, top: int = 6) -> None:
    """Print median CPU ms per stage of the left camera, and the costliest geom kinds."""
    from vslam_weather_ros.sim.render import depth_constants
    from vslam_weather_ros.sim.world import SKY_FRACTION_OF_FAR

    far = SKY_FRACTION_OF_FAR * depth_constants(model)[2]
    probe = StageProbe(model, rig, far)
    stages: dict[str, list[float]] = {'update+cull': [], 'draw calls': [], 'raster': [],
                                      'readback': []}
    untextured: list[float] = []
    overdraw, per_kind, draws = [], {}, {}
    colour: dict[str, list[float]] = {'RGBA': [], 'RGB': []}
    identical = True
    try:
        for _ in range(repeats):
            for pose in poses:
                place(pose)
                stages['update+cull'].append(probe.update(data))
                call_ms, raster_ms, passed = probe.draw(count_fragments=True)
                stages['draw calls'].append(call_ms)
                stages['raster'].append(raster_ms)
                stages['readback'].append(probe.read())
                untextured.append(probe.untextured_raster())
                rgba_ms, rgb_ms, same = probe.colour_both_ways()
                colour['RGBA'].append(rgba_ms)
                colour['RGB'].append(rgb_ms)
                identical &= same
                covered = int(np.count_nonzero(probe.depth > 0.0))
                if passed >= 0 and covered:
                    overdraw.append(passed / covered)
                kinds = probe.kinds()
                for kind in np.unique(kinds):
                    per_kind.setdefault(kind, []).append(probe.draw_only(kinds == kind))
                    draws.setdefault(kind, []).append(int(np.count_nonzero(kinds == kind)))
    finally:
        probe.close()
    total = sum(statistics.median(v) for v in stages.values())
    line = ', '.join(f'{name} {statistics.median(v):.2f}' for name, v in stages.items())
    print(f'  {world} left camera, median CPU ms: {line} (sum {total:.1f})')
    raster_ms, flat_ms = statistics.median(stages['raster']), statistics.median(untextured)
    print(f'  {world} raster without textures {flat_ms:.2f} ms: texture sampling is '
          f'{raster_ms - flat_ms:.2f} ms ({100 * (1 - flat_ms / max(raster_ms, 1e-9)):.0f} %) '
          f'of the raster')
    rgba_ms, rgb_ms = (statistics.median(colour[k]) for k in ('RGBA', 'RGB'))
    print(f'  {world} colour readback: RGBA glReadPixels {rgba_ms:.2f} ms, RGB mjr_readPixels '
          f'(the ceiling) {rgb_ms:.2f} ms, ratio {rgba_ms / max(rgb_ms, 1e-9):.2f}; '
          f'{"the same pixels" if identical else "PIXELS DIFFER"}')
    if overdraw:
        print(f'  {world} fragments shaded per covered pixel: median '
              f'{statistics.median(overdraw):.2f}, max {max(overdraw):.2f}')
    # Kinds absent from a pose cost 0 there: average over every pose rendered.
    frames = repeats * len(poses)
    ranked = sorted(per_kind, key=lambda k: -sum(per_kind[k]))
    for kind in ranked[:top]:
        ms, n = sum(per_kind[kind]) / frames, sum(draws[kind]) / frames
        print(f'    {kind:28s} {n:6.1f} draws, {ms:5.2f} ms of draw calls '
              f'({1000 * ms / max(n, 1e-9):4.0f} us a draw)')
