"""Rain, snow, falling leaves and dust grain as real 3-D geoms in the MuJoCo scene.

Why geoms in the world and not an image overlay: both cameras must see the *same* particles at
the disparity their depth implies, near ones may occlude, and fog must attenuate them by their
own distance.  Drawing them into the scene after ``mjv_updateScene`` gives all of that for free.

Determinism without state: particle ``i`` of a species has a seeded initial position ``p0_i`` in
a periodic tile the size of the box, and at simulated time ``t`` sits at
``p0_i + v t + sway_i(t)``, wrapped into the box that follows the car.  The position is a pure
function of (seed, t, box centre), so frame k is bit-identical whatever was rendered before, and
the motion between frames is continuous (a tracker sees a real falling particle, not noise).

Speed: thousands of geoms are written through one numpy structured view over
``scene.geoms`` (256-byte ``mjvGeom`` records, layout checked against the bindings at first
use), and each camera only gets the particles inside its own frustum (a draw call costs ~20 us).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
import math
from typing import Sequence

import mujoco
import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.weather_model import LEAF_COLOURS, ParticleSpecies

#: ``mjvGeom`` of MuJoCo 4.0 (include/mujoco/mjvisualize.h); verified by :func:`geom_view`.
GEOM_DTYPE = np.dtype({
    'names': ['type', 'dataid', 'objtype', 'objid', 'category', 'matid', 'texid', 'texuniform',
              'texcoord', 'segid', 'size', 'pos', 'mat', 'rgba', 'emission', 'specular',
              'shininess', 'reflectance', 'texrepeat', 'castshadow', 'label', 'camdist',
              'modelrbound', 'transparent'],
    'formats': ['<i4'] * 10 + [('<f4', (3,)), ('<f4', (3,)), ('<f4', (9,)), ('<f4', (4,)),
                               '<f4', '<f4', '<f4', '<f4', ('<f4', (2,)), 'u1', 'S100', '<f4',
                               '<f4', 'u1'],
    'offsets': [0, 4, 8, 12, 16, 20, 24, 28, 32, 36, 40, 52, 64, 100, 116, 120, 124, 128, 132,
                140, 141, 244, 248, 252],
    'itemsize': 256})

_GEOM_TYPE = {'rain': int(mujoco.mjtGeom.mjGEOM_LINE), 'snow': int(mujoco.mjtGeom.mjGEOM_SPHERE),
              'leaves': int(mujoco.mjtGeom.mjGEOM_BOX), 'dust': int(mujoco.mjtGeom.mjGEOM_LINE)}
#: Box centre ahead of the cameras along the viewing direction (m): little is wasted behind.
BOX_FORWARD_M = 5.5
#: Widest rain line in pixels (a drop right at the lens would otherwise be a wall).
MAX_LINE_PX = 5.0
#: Particles closer than this to the lens are dropped (inside the near clip plane anyway).
MIN_RANGE_M = 0.1
_view_cache: dict[int, np.ndarray] = {}


def geom_view(scene: mujoco.MjvScene) -> np.ndarray:
    """Structured numpy view (``GEOM_DTYPE``, maxgeom records) over ``scene.geoms``.

    Raises:
        SceneError: if the bindings' layout differs from :data:`GEOM_DTYPE` (another MuJoCo).
    """
    if scene.maxgeom < 2:
        raise SceneError('particles need an MjvScene with maxgeom >= 2')
    g0, g1 = scene.geoms[0], scene.geoms[1]
    base = g0.size.__array_interface__['data'][0] - GEOM_DTYPE.fields['size'][1]
    cached = _view_cache.get(base)
    if cached is not None and cached.shape[0] == scene.maxgeom:
        return cached
    checks = {'pos': g0.pos, 'mat': g0.mat, 'rgba': g0.rgba, 'texrepeat': g0.texrepeat}
    for name, arr in checks.items():
        offset = arr.__array_interface__['data'][0] - base
        if offset != GEOM_DTYPE.fields[name][1]:
            raise SceneError(f'mjvGeom layout differs from particles.GEOM_DTYPE ({name} at '
                             f'{offset}); update GEOM_DTYPE for MuJoCo {mujoco.__version__}')
    stride = g1.size.__array_interface__['data'][0] - g0.size.__array_interface__['data'][0]
    if stride != GEOM_DTYPE.itemsize:
        raise SceneError(f'mjvGeom stride is {stride}, GEOM_DTYPE expects {GEOM_DTYPE.itemsize}')
    raw = (ctypes.c_char * (scene.maxgeom * stride)).from_address(base)
    view = np.frombuffer(raw, dtype=GEOM_DTYPE, count=scene.maxgeom)
    # Scalars are not addressable through the bindings: round-trip one through both paths.
    saved = view[0].copy()
    view['emission'][0] = 0.625
    view['segid'][0] = 12345
    view['label'][0] = b'vslam'
    ok = g0.emission == 0.625 and g0.segid == 12345 and g0.label == 'vslam'
    view[0] = saved
    if not ok:
        raise SceneError('mjvGeom scalar fields differ from particles.GEOM_DTYPE')
    _view_cache[base] = view
    return view


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues for many axis-angle vectors (N, 3) -> (N, 3, 3), row-major like mjvGeom.mat."""
    angle = np.linalg.norm(axis_angle, axis=1, keepdims=True)
    axis = axis_angle / np.maximum(angle, 1e-12)
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle[:, 0]), np.sin(angle[:, 0])
    C = 1.0 - c  # noqa: N806
    return np.stack([
        np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], axis=1),
        np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], axis=1),
        np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], axis=1)], axis=1)


def _streak_mat(velocity: np.ndarray) -> np.ndarray:
    """Rotation whose z axis is along ``velocity`` (rain streaks follow the fall direction)."""
    z = velocity / np.linalg.norm(velocity)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


@dataclass
class _Field:
    """Seeded constants of one species (what does not change with time)."""

    species: ParticleSpecies
    p0: np.ndarray          # (N, 3) initial positions in one tile
    phase: np.ndarray       # (N, 2) sway phases
    spin_axis: np.ndarray   # (N, 3) unit tumbling axes (leaves)
    spin_rate: np.ndarray   # (N,) rad/s
    rgba: np.ndarray        # (N, 4) float32
    size: np.ndarray        # (N, 3) float32
    geom_type: int


class ParticleHook:
    """SceneHook: adds the visible particles of every species to each camera's scene.

    Args:
        species: from :func:`~vslam_weather_ros.sim.weather_model.particles_for`.
        seed: sequence seed; each species gets its own stream (``seed``, species index).
        camera_names: MuJoCo cameras of the rig (default: every camera of the model); the box
            centre is their mean position, so every camera of one frame sees exactly the same
            particles.
        fovx_deg, fovy_deg: the cameras' fields of view, for frustum culling.
        fx_px: focal length in pixels: rain is drawn as lines (one cheap draw each, ~3x
            cheaper than a box on llvmpipe) whose pixel width is the drop's projected width.
        far_m: particles beyond this depth are not drawn: a 8 mm streak is 0.2 px wide at
            15 m on the paper's rig, and on llvmpipe every drawn geom costs ~20-100 us.
    """

    def __init__(self, species: Sequence[ParticleSpecies], *, seed: int,
                 camera_names: Sequence[str] | None = None,
                 fovx_deg: float = 90.0, fovy_deg: float = 73.74, far_m: float = 15.0,
                 fx_px: float = 400.0) -> None:
        self.fx_px = fx_px
        self.camera_names = tuple(camera_names) if camera_names is not None else None
        self._tan_x = math.tan(math.radians(fovx_deg) / 2.0) * 1.05
        self._tan_y = math.tan(math.radians(fovy_deg) / 2.0) * 1.05
        self.far_m = far_m
        self._fields = [self._make_field(sp, np.random.default_rng([seed, index]))
                        for index, sp in enumerate(species)]
        self._cache_key: tuple[float, int] | None = None
        self._world: list[tuple[np.ndarray, np.ndarray]] = []
        self._cam_ids: dict[str, int] | None = None
        self.last_count = 0
        self.dropped = 0

    @staticmethod
    def _make_field(sp: ParticleSpecies, rng: np.random.Generator) -> _Field:
        n = sp.count
        p0 = rng.random((n, 3)) * np.asarray(sp.box_m)
        phase = rng.random((n, 2)) * 2.0 * math.pi
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        rate = sp.tumble_rad_s * (0.5 + rng.random(n))
        rgba = np.tile(np.asarray(sp.rgba, np.float32), (n, 1))
        size = np.tile(np.asarray(sp.size_m, np.float32), (n, 1))
        if sp.kind == 'leaves':
            palette = np.asarray(LEAF_COLOURS, np.float32)
            rgba[:, :3] = palette[rng.integers(0, len(palette), n)]
            size[:, :2] *= (0.7 + 0.6 * rng.random((n, 1))).astype(np.float32)
        elif sp.kind == 'snow':
            size *= (0.6 + 0.8 * rng.random((n, 1))).astype(np.float32)
        elif sp.kind == 'rain':
            rgba[:, 3] *= (0.6 + 0.4 * rng.random(n)).astype(np.float32)
        return _Field(sp, p0, phase, axis, rate, rgba, size, _GEOM_TYPE[sp.kind])

    def _camera_ids(self, model: mujoco.MjModel) -> dict[str, int]:
        if self._cam_ids is None:
            ids = {}
            names = self.camera_names
            if names is None:
                names = tuple(model.camera(i).name for i in range(model.ncam))
            for name in names:
                cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
                if cam_id < 0:
                    raise SceneError(f'ParticleHook: model has no camera {name!r}')
                ids[name] = cam_id
            self._cam_ids = ids
        return self._cam_ids

    def box_centre(self, data: mujoco.MjData) -> np.ndarray:
        """Mean camera position pushed ``BOX_FORWARD_M`` along the mean viewing direction."""
        ids = list(self._camera_ids(data.model).values())
        pos = data.cam_xpos[ids].mean(axis=0)
        forward = -data.cam_xmat[ids].reshape(-1, 3, 3)[:, :, 2].mean(axis=0)
        forward[2] = 0.0
        norm = np.linalg.norm(forward)
        if norm > 1e-9:
            pos = pos + forward / norm * BOX_FORWARD_M
        return pos

    def world_particles(self, data: mujoco.MjData) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per species: positions (N, 3) and rotations (N, 3, 3) at ``data.time`` (cached)."""
        key = (float(data.time), id(data))
        if key == self._cache_key:
            return self._world
        t = float(data.time)
        centre = self.box_centre(data)
        out = []
        for field in self._fields:
            sp = field.species
            box = np.asarray(sp.box_m)
            pos = field.p0 + np.asarray(sp.velocity_mps) * t
            if sp.sway_m > 0:
                w = 2.0 * math.pi * sp.sway_hz * t
                pos[:, 0] += sp.sway_m * np.sin(w + field.phase[:, 0])
                pos[:, 1] += sp.sway_m * np.sin(w * 0.83 + field.phase[:, 1])
            low = centre - 0.5 * box
            pos = low + np.mod(pos - low, box)
            if sp.kind == 'leaves':
                angle = field.spin_rate * t + field.phase[:, 0]
                rot = _rotation(field.spin_axis * angle[:, None])
            elif sp.kind in ('rain', 'dust'):  # motion-blurred streaks along the velocity
                rot = np.broadcast_to(_streak_mat(np.asarray(sp.velocity_mps, float)),
                                      (sp.count, 3, 3))
            else:
                rot = np.broadcast_to(np.eye(3), (sp.count, 3, 3))
            out.append((pos, rot))
        self._cache_key = key
        self._world = out
        return out

    def add_geoms(self, scene: mujoco.MjvScene, camera: str, data: mujoco.MjData) -> None:
        """Append this camera's visible particles after ``scene.ngeom`` (after mjv_updateScene)."""
        cam_id = self._camera_ids(data.model).get(camera)
        if cam_id is None:
            raise SceneError(f'ParticleHook: camera {camera!r} is not one of {self.camera_names}')
        cam_pos = data.cam_xpos[cam_id]
        cam_rot = data.cam_xmat[cam_id].reshape(3, 3)
        view = geom_view(scene)
        start = scene.ngeom
        total = 0
        self.dropped = 0
        for field, (pos, rot) in zip(self._fields, self.world_particles(data)):
            rel = pos - cam_pos
            local = rel @ cam_rot           # camera frame: x right, y up, looking along -z
            depth = -local[:, 2]
            reach = float(np.max(field.species.size_m))
            visible = ((depth > MIN_RANGE_M) & (depth < self.far_m)
                       & (np.abs(local[:, 0]) < depth * self._tan_x + reach)
                       & (np.abs(local[:, 1]) < depth * self._tan_y + reach))
            idx = np.flatnonzero(visible)
            room = scene.maxgeom - (start + total)
            if idx.size > room:
                self.dropped += idx.size - room
                idx = idx[np.argsort(depth[idx])[:room]]
            n = idx.size
            if n == 0:
                continue
            block = view[start + total:start + total + n]
            sp = field.species
            block['type'] = field.geom_type
            block['dataid'] = -1
            block['objtype'] = int(mujoco.mjtObj.mjOBJ_UNKNOWN)
            block['objid'] = -1
            block['category'] = int(mujoco.mjtCatBit.mjCAT_DECOR)
            block['matid'] = -1
            block['texid'] = -1
            block['texuniform'] = 0
            block['texcoord'] = 0
            block['segid'] = -1
            if field.geom_type == int(mujoco.mjtGeom.mjGEOM_LINE):
                # A line is drawn from pos along its z axis for size[2] metres, size[0] pixels
                # wide: centre it on the drop and give it the drop's projected width.
                half = field.size[idx, 2:3] * rot[idx, :, 2]
                block['pos'] = pos[idx] - half
                width_px = np.clip(self.fx_px * 2.0 * field.size[idx, 0] / depth[idx], 1.0,
                                   MAX_LINE_PX)
                block['size'] = np.stack([width_px, width_px, 2.0 * field.size[idx, 2]], axis=1)
            else:
                block['size'] = field.size[idx]
                block['pos'] = pos[idx]
            block['mat'] = rot[idx].reshape(n, 9)
            block['rgba'] = field.rgba[idx]
            block['emission'] = sp.emission
            block['specular'] = 0.3
            block['shininess'] = 0.3
            block['reflectance'] = 0.0
            block['texrepeat'] = 1.0
            block['castshadow'] = 0
            block['label'] = b''  # a stale label would be drawn as text over the particle
            block['camdist'] = np.linalg.norm(rel[idx], axis=1)
            block['modelrbound'] = 0.0
            block['transparent'] = 1 if sp.rgba[3] < 1.0 else 0
            total += n
        scene.ngeom = start + total
        self.last_count = total
