"""Stereo RGB + metric depth from MuJoCo, one render pass per camera, buffers reused.

Why not ``mujoco.Renderer``: it renders colour and depth in separate passes, allocates per
frame and gives no place to cull geoms or to add particles between ``mjv_updateScene`` and
``mjr_render``.  This renderer drives the low-level API (``GLContext``, ``MjrContext``,
``mjr_render``, ``mjr_readPixels``) itself:

1. ``mjv_updateScene`` for the camera;
2. frustum/size culling of the scene geoms (:mod:`vslam_weather_ros.sim.culling`);
3. scene hooks add their geoms (rain, snow, leaves: both cameras see the same 3-D particles);
4. ``mjr_render``, then ``mjr_readPixels`` for depth and ``glReadPixels`` for colour as RGBA
   (:func:`read_rgba`);
5. vertical flip (OpenGL rows start at the bottom), reversed-Z depth -> metres;
6. image hooks (fog, dust) modify RGB in place using the metric depth.

Depth convention: ``*_depth_m`` is **planar depth** (z along the optical axis, metres), the
quantity stereo disparity is a function of (d = fx * B / z); the sky is ``+inf``.  Range along
the ray, if needed, is ``z * sqrt(1 + ((u - cx) / fx)**2 + ((v - cy) / fy)**2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import time
from typing import Protocol, Sequence

import cv2
import mujoco
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.frames import matrix_to_quat
from vslam_weather_ros.sim.culling import FrustumCuller, GROUND_GROUP, lod_ranges
from vslam_weather_ros.sim.world import SKY_FRACTION_OF_FAR, SKY_NUMERIC

DEFAULT_CAMERAS: tuple[str, str] = ('left_camera', 'right_camera')

#: Mesa llvmpipe sampler flags (``GALLIVM_PERF``), read once per process when the first GL
#: context is made.  "brilinear" blends two mip levels only near a level transition instead
#: of everywhere: 4-8 % less CPU per urban pair and 4 % per terrain pair (800x600, 6 route
#: poses x 3), for a mean change of 0.1 grey level (p99 1-2, max 15-22; ORB keypoints
#: unchanged).  Unlike ``GL_LINEAR_MIPMAP_NEAREST`` (-12 %) it shows no mip bands.  Set by
#: every renderer of this package, so ``generate``, ``sim`` and the camera processes stay
#: bit-identical; an explicit ``GALLIVM_PERF`` in the environment wins.  Without effect on
#: GPU drivers.  docs/worlds_and_rendering.md, "Sampler flags".
LLVMPIPE_PERF_FLAGS = 'brilinear'

#: Rotation of a MuJoCo camera (x right, y up, looking along -z) in a FLU body frame.
R_FLU_MJCAM = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class SceneHook(Protocol):
    """Adds geoms to the scene of one camera after ``mjv_updateScene`` (and culling)."""

    def add_geoms(self, scene: mujoco.MjvScene, camera: str, data: mujoco.MjData) -> None:
        ...


class ImageHook(Protocol):
    """Modifies one camera's RGB image in place, given its planar depth in metres.

    A hook with a true ``replaces_sky`` attribute sets every sky pixel (depth ``+inf``) to a
    value independent of its input colour; the renderer then does not paint the sky first.
    """

    def apply(self, rgb: np.ndarray, depth_m: np.ndarray, camera: str) -> None:
        ...


@dataclass
class StereoFrameBuffers:
    """One stereo frame: RGB uint8 (H, W, 3), row 0 = top; planar depth float32 (H, W) m."""

    left_rgb: np.ndarray
    right_rgb: np.ndarray
    left_depth_m: np.ndarray
    right_depth_m: np.ndarray

    @classmethod
    def allocate(cls, width: int, height: int) -> StereoFrameBuffers:
        return cls(np.zeros((height, width, 3), np.uint8), np.zeros((height, width, 3), np.uint8),
                   np.zeros((height, width), np.float32), np.zeros((height, width), np.float32))

    def rgb(self, index: int) -> np.ndarray:
        return self.left_rgb if index == 0 else self.right_rgb

    def depth(self, index: int) -> np.ndarray:
        return self.left_depth_m if index == 0 else self.right_depth_m


def add_stereo_cameras(body: mujoco.MjsBody, rig: StereoRig,
                       names: Sequence[str] = DEFAULT_CAMERAS) -> None:
    """Add the rig's two cameras to a FLU body (x forward, y left, z up) of an MjSpec.

    Mount positions come from ``rig.mount_ned`` (body NED) converted to FLU; the cameras look
    along the body's +x with image rows going down, which in MuJoCo's camera convention
    (looking along -z, y up) is the rotation :data:`R_FLU_MJCAM`.
    """
    quat = matrix_to_quat(R_FLU_MJCAM)
    for cam, name in zip(('left', 'right'), names):
        pos_ned = rig.mount_ned(cam)
        pos_flu = [float(pos_ned[0]), float(-pos_ned[1]), float(-pos_ned[2])]
        body.add_camera(name=name, pos=pos_flu, quat=list(quat), fovy=rig.fovy_deg,
                        resolution=[rig.width, rig.height])


def depth_constants(model: mujoco.MjModel) -> tuple[np.float32, np.float32, float]:
    """(C, D, far_m) of MuJoCo's reversed-Z depth: planar z = D / (b + C), float32."""
    extent = model.stat.extent
    near = np.float32(model.vis.map.znear * extent)
    far = np.float32(model.vis.map.zfar * extent)
    c = -(far + near) / (far - near)
    d = -(np.float32(2) * far * near) / (far - near)
    return np.float32(-0.5 * c - 0.5), np.float32(-0.5 * d), float(far)


# When the model has the SKY_NUMERIC gradient the renderer paints the sky in numpy instead of
# drawing MuJoCo's skybox cube, which on a CPU rasteriser costs about as much as all the
# suburb's geometry (a full-screen textured pass).


class SkyPainter:
    """Gradient sky from each pixel's elevation angle, written where depth is the far plane.

    The elevation sine of pixel (u, v) is linear in the camera rotation: with the optical ray
    r = ((u - cx) / fx, (v - cy) / fy, 1), sin(elevation) = (R r)_z / |r|.  It is smooth, so
    it is evaluated on a grid 8x coarser, looked up in a 256-entry colour table and resized by
    OpenCV (bilinear); ``cv2.copyTo`` writes it under the sky mask (~1 ms per 800x600 image).
    """

    STEP = 8

    def __init__(self, rig: StereoRig, zenith_rgb: Sequence[float],
                 horizon_rgb: Sequence[float]) -> None:
        self._size = (rig.width, rig.height)
        cols = np.arange(0, rig.width + self.STEP, self.STEP, dtype=np.float32)
        rows = np.arange(0, rig.height + self.STEP, self.STEP, dtype=np.float32)
        self._u = ((cols + 0.5) - rig.cx) / rig.fx
        self._v = ((rows + 0.5) - rig.cy) / rig.fy
        self._inv_norm = 1.0 / np.sqrt(1.0 + self._u[None, :] ** 2 + self._v[:, None] ** 2)
        t = np.clip(np.linspace(-1.0, 1.0, 256), 0.0, 1.0) ** 0.55
        zen = np.asarray(zenith_rgb, np.float32)
        hor = np.asarray(horizon_rgb, np.float32)
        lut = hor[None, :] * (1.0 - t[:, None]) + zen[None, :] * t[:, None]
        self.lut = np.clip(np.rint(lut * 255.0), 0, 255).astype(np.uint8)
        # Full-size image covering exactly the coarse grid's extent, then cropped.
        self._full = np.empty((rows.size * self.STEP, cols.size * self.STEP, 3), np.uint8)

    def paint(self, rgb: np.ndarray, sky_mask: np.ndarray, cam_xmat: np.ndarray) -> None:
        """Fill ``rgb`` where ``sky_mask``; ``cam_xmat`` is MuJoCo's camera rotation (3x3)."""
        # Optical ray (u, v, 1) is (u, -v, -1) in MuJoCo camera axes (x right, y up, -z fwd).
        rz = np.asarray(cam_xmat, float).reshape(3, 3)[2]
        sine = ((rz[0] * self._u)[None, :] - (rz[1] * self._v + rz[2])[:, None]) * self._inv_norm
        index = np.clip(((sine + 1.0) * 127.5).astype(np.intp), 0, 255)
        coarse = self.lut[index]
        h, w = coarse.shape[:2]
        # Sample k of the coarse grid sits at pixel k * STEP: align centres when resizing.
        cv2.resize(coarse, (w * self.STEP, h * self.STEP), dst=self._full,
                   interpolation=cv2.INTER_LINEAR)
        shift = self.STEP // 2
        view = self._full[shift:shift + self._size[1], shift:shift + self._size[0]]
        cv2.copyTo(view, sky_mask.view(np.uint8), rgb)


def sky_gradient(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray] | None:
    """(zenith, horizon) RGB from the model's :data:`SKY_NUMERIC`, or None."""
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SKY_NUMERIC)
    if nid < 0 or model.numeric_size[nid] != 6:
        return None
    values = model.numeric_data[model.numeric_adr[nid]:model.numeric_adr[nid] + 6]
    return np.array(values[:3]), np.array(values[3:])


class StageTimes:
    """Process CPU seconds per render stage and camera, summed over frames (benchmarks).

    Process CPU time, not wall time: llvmpipe's rasteriser threads work for the draw calls
    while the calling thread waits in ``mjr_readPixels``, and their time is what a loaded
    two-core machine pays.  :meth:`start` opens a camera's clock, each :meth:`mark` charges the
    time since the previous mark to a stage of that camera.
    """

    def __init__(self) -> None:
        #: ``cpu_s[camera][stage]``: seconds summed over the frames rendered so far.
        self.cpu_s: dict[str, dict[str, float]] = {}
        self._camera = ''
        self._last = time.process_time()

    def start(self, camera: str) -> None:
        self._camera = camera
        self._last = time.process_time()

    def mark(self, stage: str) -> None:
        now = time.process_time()
        stages = self.cpu_s.setdefault(self._camera, {})
        stages[stage] = stages.get(stage, 0.0) + (now - self._last)
        self._last = now

    def per_pair(self) -> dict[str, float]:
        """Seconds per stage summed over the cameras (a stereo pair when there are two)."""
        total: dict[str, float] = {}
        for stages in self.cpu_s.values():
            for stage, seconds in stages.items():
                total[stage] = total.get(stage, 0.0) + seconds
        return total


class StereoRenderer:
    """Renders both cameras of a stereo rig into reusable buffers.

    Args:
        model: compiled model holding the two cameras.
        rig: resolution and intrinsics; camera ``fovy`` in the model must match it.
        cameras: names of the left and right cameras in the model.
        scene_hooks: called per camera after culling, before drawing.
        image_hooks: called per camera on the final RGB, with its depth.
        cull: frustum/size culling on (the output differs only by geoms under ``min_px``).
            Level-of-detail switching (model geoms named ``*__lod<k>``) stays on regardless.
        min_px: projected bounding radius (pixels) under which a geom is dropped.
        sky_depth_m: planar depth beyond which a pixel is sky (``+inf``); default
            ``SKY_FRACTION_OF_FAR * far`` (the skybox is never nearer than 0.42 * far).
        max_geom: scene capacity (model geoms + hook geoms).

    Raises:
        SceneError: missing camera, fovy mismatch or no OpenGL context.
    """

    def __init__(self, model: mujoco.MjModel, rig: StereoRig,
                 cameras: Sequence[str] = DEFAULT_CAMERAS, *,
                 scene_hooks: Sequence[SceneHook] = (), image_hooks: Sequence[ImageHook] = (),
                 cull: bool = True, min_px: float = 2.0, sky_depth_m: float | None = None,
                 max_geom: int | None = None) -> None:
        self.model = model
        self.rig = rig
        self.width, self.height = rig.width, rig.height
        self.camera_names = tuple(cameras)
        if len(self.camera_names) != 2:
            raise SceneError(f'StereoRenderer needs two camera names, got {self.camera_names}')
        self.scene_hooks = list(scene_hooks)
        self.image_hooks = list(image_hooks)
        if abs(rig.fx - rig.fy) > 1e-9 * rig.fx:
            raise SceneError(f'rig has fx={rig.fx:g} != fy={rig.fy:g}; MuJoCo renders square '
                             f'pixels only (use StereoRig.paper(width, height))')
        self._cam_ids = []
        for name in self.camera_names:
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cid < 0:
                known = [model.camera(i).name for i in range(model.ncam)]
                raise SceneError(f'camera {name!r} not in the model (cameras: {known})')
            fovy = float(model.cam_fovy[cid])
            if abs(fovy - rig.fovy_deg) > 1e-3:
                raise SceneError(
                    f'camera {name!r} has fovy {fovy:.4f} deg but the rig needs '
                    f'{rig.fovy_deg:.4f} deg ({rig.width}x{rig.height}, fy={rig.fy})')
            self._cam_ids.append(cid)
        # The offscreen buffer is read when the MjrContext is made: grow it on the model.
        if model.vis.global_.offwidth < self.width:
            model.vis.global_.offwidth = self.width
        if model.vis.global_.offheight < self.height:
            model.vis.global_.offheight = self.height
        self._C, self._D, far = depth_constants(model)
        if sky_depth_m is None:
            sky_depth_m = SKY_FRACTION_OF_FAR * far
        self.sky_depth_m = float(sky_depth_m)
        # b + C at the sky threshold (see _render_one), as float32 like the depth maths.
        self._sky_sum = float(np.float32(self._D / np.float32(self.sky_depth_m)))
        self._gl = None
        self._ctx = None
        os.environ.setdefault('GALLIVM_PERF', LLVMPIPE_PERF_FLAGS)
        try:
            self._gl = mujoco.GLContext(self.width, self.height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as err:  # noqa: BLE001 - any GL failure means no rendering
            self.close()
            raise SceneError(
                f'cannot create an OpenGL context for rendering ({err}); '
                f'set MUJOCO_GL=egl (or osmesa) and check the GPU/Mesa drivers') from err
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        if self._ctx.offWidth < self.width or self._ctx.offHeight < self.height:
            raise SceneError(
                f'offscreen buffer {self._ctx.offWidth}x{self._ctx.offHeight} is smaller than '
                f'{self.width}x{self.height}; add <visual><global offwidth="{self.width}" '
                f'offheight="{self.height}"/></visual> (world.set_offscreen_size)')
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom or model.ngeom + 4096)
        self._option = mujoco.MjvOption()
        self._cams = []
        for cid in self._cam_ids:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cid
            self._cams.append(cam)
        self._culler = FrustumCuller(self._scene, width=self.width, height=self.height,
                                     fx=rig.fx, fy=rig.fy, far_m=self.sky_depth_m,
                                     min_px=min_px, lod=lod_ranges(model),
                                     draw_last=model.geom_group == GROUND_GROUP)
        self._culler.frustum = cull
        # Raw (bottom-up) readback buffers, reused every frame.
        self._raw_rgba = np.zeros((self.height, self.width, 4), np.uint8)
        self._raw_depth = np.zeros((self.height, self.width), np.float32)
        self._sky_mask = np.zeros((self.height, self.width), bool)
        self.culled_last = [0, 0]
        #: Per-stage CPU time recorder (benchmarks set a :class:`StageTimes`); None = off.
        self.stages: StageTimes | None = None
        gradient = sky_gradient(model)
        self._sky = SkyPainter(rig, *gradient) if gradient is not None else None
        if self._sky is not None:
            self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    @property
    def scene(self) -> mujoco.MjvScene:
        return self._scene

    def set_sky_gradient(self, zenith_rgb: Sequence[float],
                         horizon_rgb: Sequence[float]) -> None:
        """Repaint the numpy sky with another gradient (e.g. an overcast grey), RGB in 0..1.

        Raises:
            SceneError: the model has no ``sky_gradient_rgb`` numeric (its skybox is drawn).
        """
        if self._sky is None:
            raise SceneError(f'model has no {SKY_NUMERIC!r} numeric: its MuJoCo skybox is '
                             f'drawn and cannot be recoloured per frame')
        self._sky = SkyPainter(self.rig, zenith_rgb, horizon_rgb)

    def render(self, data: mujoco.MjData,
               out: StereoFrameBuffers | None = None) -> StereoFrameBuffers:
        """Render both cameras at the state in ``data`` (kinematics must be current).

        ``out`` is filled in place when given (no allocation); otherwise new buffers are made.
        """
        if self._ctx is None:
            raise SceneError('StereoRenderer.render() called after close()')
        if out is None:
            out = StereoFrameBuffers.allocate(self.width, self.height)
        self._gl.make_current()
        for index, (name, cam, cid) in enumerate(zip(self.camera_names, self._cams,
                                                     self._cam_ids)):
            rgb = out.rgb(index)
            depth = out.depth(index)
            self._render_one(data, cam, cid, name, rgb, depth, index)
        return out

    def render_camera(self, data: mujoco.MjData, index: int, rgb: np.ndarray,
                      depth_m: np.ndarray) -> None:
        """Render one camera (0 = left, 1 = right) into ``rgb`` / ``depth_m`` in place.

        What :meth:`render` does for each camera; a process that renders only one camera of
        the pair (parallel generation, one camera per core) calls this.
        """
        if self._ctx is None:
            raise SceneError('StereoRenderer.render_camera() called after close()')
        self._gl.make_current()
        self._render_one(data, self._cams[index], self._cam_ids[index],
                         self.camera_names[index], rgb, depth_m, index)

    def _render_one(self, data: mujoco.MjData, cam: mujoco.MjvCamera, cid: int, name: str,
                    rgb: np.ndarray, depth: np.ndarray, index: int) -> None:
        stages = self.stages
        if stages is not None:
            stages.start(name)
        mujoco.mjv_updateScene(self.model, data, self._option, None, cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        self.culled_last[index] = self._culler.cull(data.cam_xpos[cid],
                                                    data.cam_xmat[cid].reshape(3, 3))
        if stages is not None:
            stages.mark('scene')
        for hook in self.scene_hooks:
            hook.add_geoms(self._scene, name, data)
            if stages is not None:
                stages.mark(type(hook).__name__)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(None, self._raw_depth, self._rect, self._ctx)
        read_rgba(self._raw_rgba)
        if stages is not None:
            stages.mark('draw+readback')
        np.copyto(rgb, self._raw_rgba[::-1, :, :3])
        # Reversed-Z: b = 1 at near, 0 at far; planar z = D / (b + C), computed in float32.
        # Sky (z > sky_depth_m) is b + C <= D / sky_depth_m: zeroing those first makes the
        # division give +inf there, without a boolean-indexed write (1-3 ms a camera).
        flipped = self._raw_depth[::-1]
        np.add(flipped, self._C, out=depth)
        cv2.threshold(depth, self._sky_sum, 0.0, cv2.THRESH_TOZERO, dst=depth)
        # An image hook that turns every sky pixel into its airlight whatever its colour
        # (fog, dust, rain/snow haze) would overwrite the painted sky: skip painting it.
        paint_sky = self._sky is not None and not any(
            getattr(hook, 'replaces_sky', False) for hook in self.image_hooks)
        if paint_sky:
            np.equal(depth, 0.0, out=self._sky_mask)
        with np.errstate(divide='ignore'):
            np.divide(self._D, depth, out=depth)
        if paint_sky:
            self._sky.paint(rgb, self._sky_mask, data.cam_xmat[cid])
        if stages is not None:
            stages.mark('flip+depth+sky')
        for hook in self.image_hooks:
            hook.apply(rgb, depth, name)
            if stages is not None:
                stages.mark(type(hook).__name__)

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._ctx is not None:
            # MjrContext.free deletes GL objects of whatever context is current: make it ours,
            # or closing one renderer would wipe the textures of another one alive beside it.
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> StereoRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def read_rgba(out: np.ndarray) -> None:
    """Read the bound framebuffer's colour into ``out`` (HxWx4 uint8, bottom row first).

    Why not ``mjr_readPixels``' colour: it asks for RGB, a format llvmpipe converts to row by
    row, while RGBA is its own layout, copied as it is: 0.26 against 0.72 ms a camera at
    800x600, the same pixels (2026-12-21).  Depth stays with ``mjr_readPixels``, which binds
    the offscreen buffer for reading before it reads; this reads the same buffer after it.
    """
    from OpenGL import GL  # PyOpenGL: what mujoco's own EGL/OSMesa contexts are made with

    height, width = out.shape[:2]
    GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, out)


def yaw_pitch_quat(yaw_rad: float, pitch_rad: float = 0.0) -> np.ndarray:
    """Quaternion (w, x, y, z) of a FLU body: yaw about z, then pitch about y.

    Yaw is left-positive, pitch positive = nose down; handy for placing a free camera rig in
    tests and tools.
    """
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    return np.array([cy * cp, -sy * sp, cy * sp, sy * cp])
