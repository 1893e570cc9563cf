"""Rain, snow, falling leaves and dust grain as real 3-D objects in the MuJoCo scene.

Why geoms in the world and not an image overlay: both cameras must see the *same* particles at
the disparity their depth implies, near ones may occlude, and fog must attenuate them by their
own distance.  Drawing them into the scene after ``mjv_updateScene`` gives all of that for free.

Determinism without state: particle ``i`` of a species has a seeded initial position ``p0_i`` in
a periodic tile the size of the box, and at simulated time ``t`` sits at
``p0_i + v t + sway_i(t)``, wrapped into the box that follows the car.  The position is a pure
function of (seed, t, box centre), so frame k is bit-identical whatever was rendered before, and
the motion between frames is continuous (a tracker sees a real falling particle, not noise).

Speed: each camera only gets the particles inside its own frustum.  Rain, dust and snow are
written as triangles into the few particle skins every world carries (one draw call per skin
instead of one per particle, :mod:`~vslam_weather_ros.sim.particle_skins`); leaves, and every
species in a model without those skins, are geoms written through one numpy structured view
over ``scene.geoms`` (256-byte ``mjvGeom`` records, layout checked against the bindings at
first use).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
import math
from typing import Sequence

import mujoco
import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.particle_skins import (flakes, LAYOUTS, ParticleSkins, SkinStyle,
                                                  streak_quads, unlit_style)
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


def _alpha_bins(rgba: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Each particle's bin of equal alpha width, and each bin's mean colour (float32)."""
    alpha = rgba[:, 3].astype(float)
    low, high = float(alpha.min()), float(alpha.max())
    if bins == 1 or high - low < 1e-6:
        which = np.zeros(len(alpha), np.int64)
    else:
        which = np.minimum((alpha - low) / (high - low) * bins, bins - 1).astype(np.int64)
    means = np.tile(rgba.mean(axis=0), (bins, 1))
    for b in range(bins):
        if np.any(which == b):
            means[b] = rgba[which == b].mean(axis=0)
    return which, means.astype(np.float32)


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
    skin_bin: np.ndarray    # (N,) which of the species' skins draws the particle
    bin_rgba: np.ndarray    # (bins, 4) float32: a skin's one colour, its particles' mean


class ParticleHook:
    """SceneHook: adds the visible particles of every species to each camera's scene.

    Args:
        species: from :func:`~vslam_weather_ros.sim.weather_model.particles_for`.
        seed: sequence seed; each species gets its own stream (``seed``, species index).
        camera_names: MuJoCo cameras of the rig (default: every camera of the model); the box
            centre is their mean position, so every camera of one frame sees exactly the same
            particles.
        fovx_deg, fovy_deg: the cameras' fields of view, for frustum culling.
        fx_px: focal length in pixels: a rain or dust streak is as many pixels wide as the
            drop's projected width (a quad in the skins, a GL line as a geom).
        far_m: particles beyond this depth are not drawn: a 8 mm streak is 0.2 px wide at
            15 m on the paper's rig, and on llvmpipe every drawn particle costs.

    Attributes:
        last_count: particles drawn for the last camera (skins and geoms).
        dropped: visible particles left out for want of skin or scene capacity (farthest).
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
        self._skin_model: mujoco.MjModel | None = None
        self._particle_skins: ParticleSkins | None = None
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
        skin_bin, bin_rgba = _alpha_bins(rgba, LAYOUTS[sp.kind].bins if sp.kind in LAYOUTS else 1)
        return _Field(sp, p0, phase, axis, rate, rgba, size, _GEOM_TYPE[sp.kind], skin_bin,
                      bin_rgba)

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

    def _skins(self, model: mujoco.MjModel) -> ParticleSkins | None:
        if self._skin_model is not model:
            self._skin_model = model
            self._particle_skins = ParticleSkins.of(model)
        return self._particle_skins

    def add_geoms(self, scene: mujoco.MjvScene, camera: str, data: mujoco.MjData) -> None:
        """Append this camera's visible particles after ``scene.ngeom`` (after mjv_updateScene).

        Rain, dust and snow go into the model's particle skins when it has them (one skin geom
        appended per filled skin), leaves and every species of a model without them as geoms.
        """
        cam_id = self._camera_ids(data.model).get(camera)
        if cam_id is None:
            raise SceneError(f'ParticleHook: camera {camera!r} is not one of {self.camera_names}')
        cam_pos = data.cam_xpos[cam_id]
        cam_rot = data.cam_xmat[cam_id].reshape(3, 3)
        view = geom_view(scene)
        skins = self._skins(data.model)
        if skins is not None:
            skins.clear(scene)
        start = scene.ngeom
        total = 0
        drawn = 0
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
            if skins is not None and field.species.kind in LAYOUTS:
                added, count = self._fill_skins(scene, view, start + total, skins, field, pos,
                                                rot, idx, depth, cam_pos, data.model)
                total += added
                drawn += count
                continue
            room = scene.maxgeom - (start + total)
            if idx.size > room:
                self.dropped += idx.size - room
                idx = idx[np.argsort(depth[idx])[:room]]
            n = idx.size
            if n == 0:
                continue
            block = view[start + total:start + total + n]
            sp = field.species
            _decor(block, field.geom_type)
            if field.geom_type == int(mujoco.mjtGeom.mjGEOM_LINE):
                # A line is drawn from pos along its z axis for size[2] metres, size[0] pixels
                # wide: centre it on the drop and give it the drop's projected width.
                half = field.size[idx, 2:3] * rot[idx, :, 2]
                block['pos'] = pos[idx] - half
                width_px = self._line_px(field, idx, depth)
                block['size'] = np.stack([width_px, width_px, 2.0 * field.size[idx, 2]], axis=1)
            else:
                block['size'] = field.size[idx]
                block['pos'] = pos[idx]
            block['mat'] = rot[idx].reshape(n, 9)
            block['rgba'] = field.rgba[idx]
            block['emission'] = sp.emission
            block['specular'] = 0.3
            block['shininess'] = 0.3
            block['camdist'] = np.linalg.norm(rel[idx], axis=1)
            block['transparent'] = 1 if sp.rgba[3] < 1.0 else 0
            total += n
            drawn += n
        scene.ngeom = start + total
        self.last_count = drawn

    def _line_px(self, field: _Field, idx: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Projected width of a streak in pixels, 1..MAX_LINE_PX (the drop's own width)."""
        return np.clip(self.fx_px * 2.0 * field.size[idx, 0] / depth[idx], 1.0, MAX_LINE_PX)

    def _fill_skins(self, scene: mujoco.MjvScene, view: np.ndarray, slot: int,
                    skins: ParticleSkins, field: _Field, pos: np.ndarray, rot: np.ndarray,
                    idx: np.ndarray, depth: np.ndarray, cam_pos: np.ndarray,
                    model: mujoco.MjModel) -> tuple[int, int]:
        """Write the visible particles of ``field`` into its skins; (geoms added, particles).

        One pass over all of the species' visible particles (numpy costs per call, not per
        particle), sorted by skin and, within a skin, far to near: the translucent triangles
        of one skin blend in that order.
        """
        sp = field.species
        layout = LAYOUTS[sp.kind]
        which = field.skin_bin[idx]
        order = np.lexsort((-depth[idx], which))
        idx, which = idx[order], which[order]
        bounds = np.searchsorted(which, np.arange(layout.bins + 1))
        keep = []
        for index in range(layout.bins):  # over capacity: the farthest (first) are dropped
            lo, hi = int(bounds[index]), int(bounds[index + 1])
            self.dropped += max(0, hi - lo - layout.capacity)
            keep.append((max(lo, hi - layout.capacity), hi))
        sel = idx[np.concatenate([np.arange(lo, hi) for lo, hi in keep])]
        if sel.size == 0:
            return 0, 0
        if sp.kind == 'snow':
            vertices, normals = flakes(pos[sel], field.size[sel, 0].astype(float))
            style = SkinStyle(field.bin_rgba, sp.emission, 0.3, 0.3)
        else:  # rain, dust: what MuJoCo's unlit lines of the same width would cover
            # (OpenGL rounds a line's width to whole pixels, at least one)
            width_px = np.maximum(np.floor(self._line_px(field, sel, depth)
                                           * model.vis.global_.linewidth + 0.5), 1.0)
            # a species' streaks share one direction, its velocity (world_particles)
            vertices = streak_quads(pos[sel], rot[0, :, 2], field.size[sel, 2].astype(float),
                                    0.5 * width_px * depth[sel] / self.fx_px, cam_pos)
            style, normal = unlit_style(field.bin_rgba, scene)
            normals = np.broadcast_to(normal, vertices.shape)
        counts = np.array([hi - lo for lo, hi in keep])
        starts = np.concatenate([[0], np.cumsum(counts)])
        filled = np.flatnonzero(counts)
        # Segments between successive filled bins' starts hold exactly one bin each.
        centres = np.add.reduceat(pos[sel], starts[filled], axis=0) / counts[filled][:, None]
        room = scene.maxgeom - slot
        if filled.size > room:
            self.dropped += int(counts[filled[room:]].sum())
            filled, centres = filled[:room], centres[:room]
        skin_ids = [skins.write(scene, sp.kind, int(index),
                                vertices[starts[index]:starts[index + 1]],
                                normals[starts[index]:starts[index + 1]]) for index in filled]
        if not skin_ids:
            return 0, 0
        block = view[slot:slot + len(skin_ids)]
        _decor(block, int(mujoco.mjtGeom.mjGEOM_SKIN))
        block['objtype'] = int(mujoco.mjtObj.mjOBJ_SKIN)
        block['objid'] = skin_ids
        block['pos'] = centres
        block['size'] = 0.0
        block['mat'] = _IDENTITY9
        block['rgba'] = style.rgba[filled]
        block['emission'] = style.emission
        block['specular'] = style.specular
        block['shininess'] = style.shininess
        block['camdist'] = np.linalg.norm(centres - cam_pos, axis=1)
        block['transparent'] = style.rgba[filled, 3] < 1.0
        return len(skin_ids), int(counts[filled].sum())


_IDENTITY9 = np.eye(3).reshape(9)


def _decor(block: np.ndarray, geom_type: int) -> None:
    """The fields every particle geom shares: decor, no material, no texture, no label."""
    block['type'] = geom_type
    block['dataid'] = -1
    block['objtype'] = int(mujoco.mjtObj.mjOBJ_UNKNOWN)
    block['objid'] = -1
    block['category'] = int(mujoco.mjtCatBit.mjCAT_DECOR)
    block['matid'] = -1
    block['texid'] = -1
    block['texuniform'] = 0
    block['texcoord'] = 0
    block['segid'] = -1
    block['reflectance'] = 0.0
    block['texrepeat'] = 1.0
    block['castshadow'] = 0
    block['label'] = b''  # a stale label would be drawn as text over the particle
    block['modelrbound'] = 0.0
