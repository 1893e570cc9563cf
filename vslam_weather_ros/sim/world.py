"""The two worlds of the paper, rebuilt procedurally: a suburb (AirSimNH) and rough terrain.

:func:`build_world` returns an uncompiled :class:`mujoco.MjSpec` holding world geometry only
(ground, roads, houses, props, vegetation, sky, sun); the vehicle and its cameras are attached by
the simulator.  Everything is seeded: the same ``(world, seed, weather)`` gives the same
compiled model (geoms, textures, heightfields, materials), bit for bit.

World frame: MuJoCo's z-up world *is* the ROS ``map`` frame (FLU: x forward at the start pose,
y left, z up).  AirSim NED coordinates map to it by ``(x, y, z)_ned = (x, -y, -z)_mujoco``; the
route of the paper (NED, turning right four times) therefore runs towards MuJoCo's -y.

Only the ground (plane or heightfield tiles) collides; roads, curbs and props are visual, so a
car that drifts a little cannot snag a curb and the physics cost stays at one contact surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable, Iterable, Iterator

import cv2
import mujoco
import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim import textures as tx
from vslam_weather_ros.sim.culling import GROUND_GROUP, lod_name, LOD_SWITCH_NUMERIC
from vslam_weather_ros.sim.ground_mesh import grid_normals, Regions, tile_parts
from vslam_weather_ros.sim.particle_skins import add_particle_skins
from vslam_weather_ros.sim.road_pieces import road_pieces, RoadPiece
from vslam_weather_ros.sim.static_mesh import add_mesh_geom, StaticBatcher
from vslam_weather_ros.weather import WeatherParams

WORLDS: tuple[str, ...] = ('urban', 'terrain')

#: Near/far clip distances in metres; MuJoCo stores them as fractions of ``stat.extent``.
#: The skybox is a cube drawn far out: measured, its planar depth is never below 0.42 * far,
#: and it hides geometry beyond it, so far is chosen well past the farthest geometry.
ZNEAR_M = 0.2
ZFAR_M = 5000.0
#: Planar depth beyond this is sky (skybox >= 0.42 * ZFAR_M; all geometry lies closer).
SKY_FRACTION_OF_FAR = 0.35
SKY_DEPTH_M = SKY_FRACTION_OF_FAR * ZFAR_M
#: Model numeric with the sky gradient (zenith RGB, horizon RGB in 0..1) that StereoRenderer
#: paints in numpy instead of drawing the skybox cube.
SKY_NUMERIC = 'sky_gradient_rgb'

#: Road / corridor centre lines (NED x, y): the straight legs the simulator's car actually
#: drives on the paper's step table (``simulator.route_legs_ned(drive_route(SimConfig(w)))``,
#: rounded to 0.1 m; the car's turns end ~10 m past each target and drift ~1 deg, hence the
#: skew).  test_route checks the drive stays within 3 m of these lines; re-measure if the car's
#: dynamics change.  The last leg runs back onto the first one: the loop closes on one road.
URBAN_LEGS_NED: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (
    ((-12.0, 0.0), (125.3, 0.0)),
    ((125.3, 0.0), (122.8, 121.7)),
    ((122.8, 121.7), (-120.0, 124.9)),
    ((-120.0, 124.9), (-122.1, 6.6)),
    ((-122.1, 6.6), (15.4, 2.1)),
)
TERRAIN_LEGS_NED: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (
    ((-12.0, 0.0), (124.6, -0.2)),
    ((124.6, -0.2), (123.6, 122.9)),
    ((123.6, 122.9), (-150.3, 122.6)),
    ((-150.3, 122.6), (-152.8, -38.9)),
    ((-152.8, -38.9), (14.7, -44.5)),
)

#: Direction the sunlight travels (world/FLU, unit): the sun stands in the south-east (NED x is
#: north), 55 deg high.
SUN_DIRECTION = np.array([0.45, 0.35, -0.82]) / np.linalg.norm([0.45, 0.35, -0.82])

ROAD_WIDTH_M = 10.0
#: The road is drawn in segments this long, each with its own piece of the road atlas.
ROAD_SEGMENT_M = 10.0
#: The road atlas holds this many variants squared (see :mod:`road_pieces`).
ROAD_ATLAS_COLUMNS = 4
SIDEWALK_WIDTH_M = 2.5
SIDEWALK_PERIOD_M = 10.0
#: Slabs per sidewalk texture repeat, each way (0.625 m slabs).  Each 10 m of a sidewalk shows
#: the texture shifted by a whole number of slabs, so the joints stay one lattice.
SIDEWALK_SLABS = 16
CURB_HEIGHT_M = 0.12
#: Street furniture: one item at most per slot this long, placed off its centre by up to
#: :data:`STREET_JITTER_M` either way (no lattice along the street: issue 9).
STREET_SLOT_M = 9.0
STREET_JITTER_M = 3.5


@dataclass
class WorldSpec:
    """A world ready for the simulator to add a car and compile.

    Attributes:
        name: ``'urban'`` or ``'terrain'``.
        spec: world geometry only (no cameras, no vehicle).
        extent_m: size of the scene (``stat.extent``); near/far planes are fractions of it.
        seed: the seed everything was drawn from.
        weather: weather the road material was made for (road cover lives there).
        legs_ned: the road/corridor centre lines the world was laid out around.
        contents: centres (N, 3) of the static primitives (boxes, cylinders, ellipsoids) of
            each material; they are merged into chunked meshes (:mod:`static_mesh`), so the
            compiled model's geom count no longer says what the world contains.
    """

    name: str
    spec: mujoco.MjSpec
    extent_m: float
    seed: int
    weather: WeatherParams
    legs_ned: tuple = ()
    #: Centres (N, 3) of the static primitives per material, however they are drawn.
    contents: dict = field(default_factory=dict)
    _height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(repr=False, default=None)

    def ground_height(self, x_ned: float, y_ned: float) -> float:
        """Ground surface height (metres, positive up) under an AirSim NED point."""
        return float(self._height_fn(np.asarray([x_ned], float),
                                     -np.asarray([y_ned], float))[0])

    def ground_height_flu(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Vectorised ground height at MuJoCo/FLU (x, y)."""
        return self._height_fn(np.asarray(x, float), np.asarray(y, float))


def build_world(world: str, *, seed: int, weather: WeatherParams = WeatherParams(),
                width: int = 800, height: int = 600) -> WorldSpec:
    """Build the MjSpec of ``world`` ('urban' or 'terrain').

    Args:
        world: which map.
        seed: seeds every texture and placement.
        weather: only the road material depends on it (road wetness/snow/leaves).
        width, height: the largest image a renderer will draw (sets the offscreen buffer).

    Raises:
        SceneError: unknown world name.
    """
    if world not in WORLDS:
        raise SceneError(f'unknown world {world!r}; valid worlds: {", ".join(WORLDS)}')
    builder = _UrbanBuilder if world == 'urban' else _TerrainBuilder
    out = builder(seed, weather).build()
    set_offscreen_size(out.spec, width, height)
    add_particle_skins(out.spec)  # hidden unless a weather's particles fill them
    return out


def set_offscreen_size(spec: mujoco.MjSpec, width: int, height: int) -> None:
    """Grow the offscreen framebuffer to at least width x height (before compile)."""
    spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), int(width))
    spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), int(height))


def apply_visual_settings(spec: mujoco.MjSpec, extent_m: float, *,
                          sky_top: tuple = (0.36, 0.56, 0.86),
                          sky_horizon: tuple = (0.86, 0.90, 0.95), sun: bool = True) -> None:
    """Render settings shared by every world (and by test scenes that must behave alike).

    ``numslices`` 12 halves the cost of curved geoms (baked into the MjrContext, so it must be
    set before compile); no shadows and no MSAA (each costs more than a whole frame on the CPU);
    headlight off so the sun alone lights the scene; ``stat.extent`` fixed so the near/far
    planes (fractions of it) are :data:`ZNEAR_M` / :data:`ZFAR_M` whatever is added later.
    """
    vis = spec.visual
    vis.quality.numslices = 12
    vis.quality.numstacks = 8
    vis.quality.offsamples = 0
    vis.quality.shadowsize = 0
    vis.headlight.ambient = [0.0, 0.0, 0.0]
    vis.headlight.diffuse = [0.0, 0.0, 0.0]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    spec.stat.extent = float(extent_m)
    spec.stat.center = [0.0, 0.0, 0.0]
    vis.map.znear = ZNEAR_M / extent_m
    vis.map.zfar = ZFAR_M / extent_m
    vis.map.haze = 0.0
    # The skybox stays in the model (other viewers show it); StereoRenderer paints the same
    # gradient in numpy from the numeric instead of drawing the cube (render.SKY_NUMERIC).
    spec.add_texture(name='sky', type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=512, height=512,
                     rgb1=list(sky_top), rgb2=list(sky_horizon))
    spec.add_numeric(name=SKY_NUMERIC, data=list(sky_top) + list(sky_horizon), size=6)
    if sun:
        light = spec.worldbody.add_light(name='sun', type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                                         castshadow=False)
        light.dir = SUN_DIRECTION
        light.pos = [0.0, 0.0, 200.0]
        light.diffuse = [0.75, 0.72, 0.66]
        light.ambient = [0.42, 0.44, 0.48]
        light.specular = [0.2, 0.2, 0.2]


def route_poses_flu(world: WorldSpec, count: int) -> list[tuple[np.ndarray, float]]:
    """``count`` poses (ground position FLU (3,), yaw rad) evenly spread along the road legs.

    For tools and tests that need views along the route without driving the car (benchmarks,
    ORB counts, sample frames).  Position z is the ground height; add the camera mount.
    """
    total = route_length_m(world)
    return [route_pose_at(world, s) for s in (np.arange(count) + 0.5) / count * total]


def route_length_m(world: WorldSpec) -> float:
    """Length of the road legs, end to end (metres)."""
    return float(sum(np.linalg.norm(b - a) for a, b in _legs_flu(world.legs_ned)))


def route_pose_at(world: WorldSpec, s_m: float) -> tuple[np.ndarray, float]:
    """Pose (ground position FLU (3,), yaw rad) ``s_m`` metres along the legs (clamped)."""
    legs = _legs_flu(world.legs_ned)
    lengths = np.array([np.linalg.norm(b - a) for a, b in legs])
    ends = np.cumsum(lengths)
    s = float(np.clip(s_m, 0.0, ends[-1]))
    i = min(int(np.searchsorted(ends, s)), len(legs) - 1)
    a, b = legs[i]
    p = a + (b - a) * (s - ends[i] + lengths[i]) / lengths[i]
    z = float(world.ground_height_flu(np.array([p[0]]), np.array([p[1]]))[0])
    return np.array([p[0], p[1], z]), math.atan2(b[1] - a[1], b[0] - a[0])


def _road_texture(rng: np.random.Generator, weather: WeatherParams) -> np.ndarray:
    """Road surface atlas (float RGB, square).  Road cover plugs in HERE.

    4 x 4 variants of a 10 m x 20 m strip (:func:`textures.road_variant`, columns across the
    road, rows along it); the road mesh deals a variant, half and orientation per 10 m
    segment (:data:`ROAD_ATLAS_COLUMNS`, :func:`road_pieces.road_pieces`).  Wet/snow/leaf
    cover is blended in by :mod:`vslam_weather_ros.sim.road_cover` (seeded mask whose
    covered fraction of the atlas equals the level).  Its noise comes from a *spawned*
    generator, so the world's other textures are identical in every weather.
    """
    from vslam_weather_ros.sim.road_cover import apply_road_cover, leaf_carpet, snow_shade
    from vslam_weather_ros.sim.weather_model import weather_model

    cover_rng = rng.spawn(1)[0]
    img = tx.atlas([tx.road_variant(rng, width_m=ROAD_WIDTH_M, length_m=2 * ROAD_SEGMENT_M)
                    for _ in range(ROAD_ATLAS_COLUMNS ** 2)], ROAD_ATLAS_COLUMNS)
    cover = weather_model(weather).road
    if cover.active:
        # their own streams: the cover masks stay those of every weather
        shade_rng, carpet_rng = cover_rng.spawn(2)
        strip = {'width_m': ROAD_WIDTH_M, 'length_m': 2 * ROAD_SEGMENT_M}
        shade = carpet = None
        if cover.snow > 0:
            shade = snow_shade(shade_rng, img.shape[0], ROAD_ATLAS_COLUMNS,
                               segment_m=ROAD_SEGMENT_M, **strip)
        if cover.leaves > 0:
            carpet = leaf_carpet(carpet_rng, img.shape[0], cells=ROAD_ATLAS_COLUMNS, **strip)
        img, _ = apply_road_cover(img, cover, cover_rng, shade, carpet)
    return img


def _road_material(weather: WeatherParams) -> dict[str, float]:
    """Road material properties (wet roads get darker/more specular HERE)."""
    from vslam_weather_ros.sim.road_cover import road_material
    from vslam_weather_ros.sim.weather_model import weather_model

    return road_material(weather_model(weather).road,
                         {'specular': 0.15, 'shininess': 0.2, 'reflectance': 0.0})


# --------------------------------------------------------------------------------------------
# Shared building blocks


class _Builder:
    """Common MjSpec plumbing: textures, materials, visual settings, primitive adders."""

    name = ''
    extent_m = 600.0
    #: Static visual primitives with a bounding radius under this are *details* (see
    #: static_mesh): drawn only within the first LOD band of the world.
    DETAIL_RADIUS_M = 1.5
    BATCHABLE = ('box', 'cylinder', 'ellipsoid')

    def __init__(self, seed: int, weather: WeatherParams) -> None:
        self.seed = int(seed)
        self.weather = weather
        self.spec = mujoco.MjSpec()
        self.spec.modelname = f'vslam_weather_{self.name}'
        self.spec.compiler.degree = False
        self.body = self.spec.worldbody
        self._count = 0
        self.batch = StaticBatcher(detail_radius_m=self.DETAIL_RADIUS_M,
                                   slices=12, stacks=8)
        self._materials: dict[str, tuple[mujoco.MjsMaterial, tuple, bool]] = {}
        self._geom_materials: set[str] = set()

    def rng(self, purpose: str) -> np.random.Generator:
        """An independent stream per purpose, so adding one prop never shifts the others."""
        key = [self.seed, WORLDS.index(self.name)] + [ord(c) for c in purpose]
        return np.random.default_rng(key)

    def setup_visual(self, sky_top: tuple, sky_horizon: tuple) -> None:
        apply_visual_settings(self.spec, self.extent_m, sky_top=sky_top, sky_horizon=sky_horizon)

    def texture(self, name: str, img: np.ndarray) -> str:
        data = tx.to_uint8(img) if img.dtype != np.uint8 else img
        h, w = data.shape[:2]
        tex = self.spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D,
                                    width=w, height=h, nchannel=3)
        tex.data = np.ascontiguousarray(data).tobytes()
        return name

    def material(self, name: str, texture: str | None = None, *, rgba=(1, 1, 1, 1),
                 texrepeat=(1.0, 1.0), texuniform: bool = False, specular: float = 0.05,
                 shininess: float = 0.1, reflectance: float = 0.0) -> str:
        mat = self.spec.add_material(name=name, rgba=list(rgba), texrepeat=list(texrepeat),
                                     texuniform=texuniform, specular=specular,
                                     shininess=shininess, reflectance=reflectance)
        if texture is not None:
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
        self._materials[name] = (mat, tuple(texrepeat), bool(texuniform))
        return name

    def atlas_material(self, name: str, items: dict[str, tuple[np.ndarray, tuple[int, int]]],
                       **props) -> None:
        """One textured material for many small ones (draw calls: :mod:`static_mesh`).

        ``items`` maps each member material name to (float RGB image, (repeat across,
        repeat along)); the image is tiled by its repeat before packing, so a primitive's
        0..1 texture coordinates show it as often as the member's texrepeat did.
        """
        tiled = {k: np.tile(img, (rep[1], rep[0], 1)) for k, (img, rep) in items.items()}
        img, rects = tx.pack_atlas(tiled)
        self.material(name, self.texture(name, img), **props)
        for member, rect in rects.items():
            self._materials[member] = (self._materials[name][0], (1.0, 1.0), False)
            self.batch.alias(member, name, rect)

    def _rgba_material(self, rgba) -> str:
        """A material for a plain-coloured primitive (MuJoCo's defaults for geom colours)."""
        name = 'rgba_' + '_'.join(f'{int(round(c * 100)):03d}' for c in rgba)
        if name not in self._materials:
            self.material(name, rgba=tuple(rgba), specular=0.5, shininess=0.5)
        return name

    def finish_static(self) -> None:
        """Merge the collected primitives into chunked meshes (see :mod:`static_mesh`).

        Their materials get ``texrepeat`` 1 (the repeat is baked into the texture
        coordinates); a material may not also dress an ordinary geom.
        """
        used = {self.batch._aliases.get(k, (k,))[0] for k in self.batch.placed}
        shared = used & self._geom_materials
        if shared:
            raise SceneError(f'materials {sorted(shared)} used by meshes and by plain geoms')
        for name in used:
            mat = self._materials[name][0]
            mat.texrepeat = [1.0, 1.0]
            mat.texuniform = False
        self.contents = {k: np.array(v) for k, v in self.batch.placed.items()}
        self.batch.emit(self.spec, self.body)

    def geom(self, kind: str, size: Iterable[float], pos: Iterable[float], *, material: str = '',
             rgba=None, quat=None, collide: bool = False, batch: bool = True,
             uv_offset: tuple[float, float] = (0.0, 0.0), **extra) -> mujoco.MjsGeom | None:
        """Add a primitive (None when it went to the mesh batcher).

        Static visual boxes, cylinders and ellipsoids are merged (:mod:`static_mesh`);
        anything else, or ``batch=False``, becomes a geom.
        """
        self._count += 1
        if batch and not collide and kind in self.BATCHABLE and not extra:
            self._batch_primitive(kind, size, pos, material, rgba, quat, uv_offset)
            return None
        if material:
            self._geom_materials.add(material)
        gtype = getattr(mujoco.mjtGeom, f'mjGEOM_{kind.upper()}')
        g = self.body.add_geom(type=gtype, size=list(size), pos=list(pos), **extra)
        if material:
            g.material = material
        if rgba is not None:
            g.rgba = list(rgba)
        if quat is not None:
            g.quat = list(quat)
        if not collide:
            g.contype = 0
            g.conaffinity = 0
        g.group = 0
        return g

    def _batch_primitive(self, kind: str, size, pos, material: str, rgba, quat,
                         uv_offset: tuple[float, float]) -> None:
        if not material:
            material = self._rgba_material(rgba)
        _, repeat, uniform = self._materials[material]
        size = [float(x) for x in size]
        if kind == 'box':
            self.batch.box(material, size, pos, quat, uv='metric' if uniform else 'face',
                           repeat=repeat, offset=uv_offset)
        elif kind == 'cylinder':
            self.batch.cylinder(material, size[0], size[1], pos, quat, repeat=repeat)
        else:
            self.batch.ellipsoid(material, size, pos, quat, repeat=repeat)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def _quat_mul(a: list[float], b: list[float]) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw]


def _legs_flu(legs_ned) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.array([a[0], -a[1]]), np.array([b[0], -b[1]])) for a, b in legs_ned]


def _distance_to_legs(x: np.ndarray, y: np.ndarray, legs_flu) -> np.ndarray:
    """Distance (m) of FLU points to the nearest leg segment."""
    best = np.full(np.broadcast(x, y).shape, np.inf)
    for a, b in legs_flu:
        d = b - a
        t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / float(d @ d), 0.0, 1.0)
        best = np.minimum(best, np.hypot(x - a[0] - t * d[0], y - a[1] - t * d[1]))
    return best


class _Rects:
    """Axis-aligned occupied footprints (x0, y0, x1, y1) for rejection-sampled layout."""

    def __init__(self) -> None:
        self.items: list[tuple[float, float, float, float]] = []

    def free(self, r: tuple[float, float, float, float], margin: float = 0.0) -> bool:
        x0, y0, x1, y1 = r
        for a0, b0, a1, b1 in self.items:
            if x0 < a1 + margin and x1 > a0 - margin and y0 < b1 + margin and y1 > b0 - margin:
                return False
        return True

    def add(self, r: tuple[float, float, float, float]) -> None:
        self.items.append(r)


def _rect(cx: float, cy: float, hx: float, hy: float) -> tuple[float, float, float, float]:
    return (cx - hx, cy - hy, cx + hx, cy + hy)


# --------------------------------------------------------------------------------------------
# Urban


class _UrbanBuilder(_Builder):
    name = 'urban'
    extent_m = 600.0
    #: Detail chunks (signs, plates, hedges...: radius < DETAIL_RADIUS_M) are drawn while their
    #: chunk centre is nearer than this; a 0.6 m object there is 2 px, where the per-geom size
    #: culling used to drop it.
    DETAIL_DRAW_M = 120.0

    WALLS = ((0.86, 0.82, 0.72), (0.78, 0.80, 0.82), (0.88, 0.76, 0.62), (0.70, 0.74, 0.66),
             (0.92, 0.90, 0.86), (0.74, 0.62, 0.54), (0.66, 0.72, 0.80))
    ROOFS = ((0.55, 0.22, 0.18), (0.30, 0.30, 0.32), (0.42, 0.30, 0.22), (0.25, 0.32, 0.40))
    FACADE_VARIANTS = 2
    GRASS_TILE_M = 160.0
    GRASS_CELL_M = 8.0
    GRASS_REGION_M = 20.0
    GRASS_PERIOD_M = 8.0
    SIGN_COLORS = {'sign_red': (0.75, 0.08, 0.08), 'sign_white': (0.95, 0.95, 0.95),
                   'sign_black': (0.05, 0.05, 0.05), 'sign_yellow': (0.9, 0.75, 0.1)}
    CAR_COLORS = ((0.7, 0.1, 0.1), (0.1, 0.2, 0.6), (0.85, 0.85, 0.85), (0.1, 0.1, 0.1),
                  (0.5, 0.5, 0.55), (0.2, 0.45, 0.25), (0.8, 0.6, 0.1))

    def build(self) -> WorldSpec:
        self.setup_visual((0.36, 0.56, 0.86), (0.86, 0.90, 0.95))
        self.legs = _legs_flu(URBAN_LEGS_NED)
        self.occupied = _Rects()
        self.make_materials()
        self.ground()
        self.roads()
        self.houses()
        self.street_furniture()
        self.forest_ring()
        self.spec.add_numeric(name=LOD_SWITCH_NUMERIC, data=[self.DETAIL_DRAW_M], size=1)
        self.finish_static()
        return WorldSpec(self.name, self.spec, self.extent_m, self.seed, self.weather,
                         URBAN_LEGS_NED, self.contents,
                         lambda x, y: np.zeros(np.broadcast(x, y).shape))

    def make_materials(self) -> None:
        rng = self.rng('materials')
        self.material('grass', self.texture('grass', tx.grass(rng, 512)), texrepeat=(0.25, 0.25),
                      texuniform=True)
        # The drawn lawn: 8 m of grass per repeat, under per-region rotations and offsets
        # (ground_mesh).  One texture: each further variant would be a draw call per tile.
        self.material('lawn', self.texture('lawn', tx.grass(rng, 1024)))
        # Its own stream: road cover may draw any number of samples without changing any
        # other texture, so two weathers differ on the road only.
        self.texture('road', _road_texture(self.rng('road'), self.weather))
        # 10 m of slabs per texture repeat, each 10 m of a strip at its own offset (roads()).
        self.material('sidewalk', self.texture('sidewalk', tx.concrete(
            rng, 1024, slab_px=1024 // SIDEWALK_SLABS)),
                      texrepeat=(1.0 / SIDEWALK_PERIOD_M, 1.0 / SIDEWALK_PERIOD_M),
                      texuniform=True)
        # Walls, doors, chimneys, wheels: one atlas (face-mapped, matte).  Two facade
        # variants per wall colour and storey count: no house is a stamped copy of another.
        houses = {}
        for i, wall in enumerate(self.WALLS):
            for k in range(self.FACADE_VARIANTS):
                houses[f'facade{i * self.FACADE_VARIANTS + k}'] = (tx.facade(
                    rng, wall, floors=2, columns=int(rng.integers(3, 5))), (1, 1))
                houses[f'bungalow{i * self.FACADE_VARIANTS + k}'] = (tx.facade(
                    rng, wall, floors=1, columns=int(rng.integers(3, 5))), (1, 1))
            houses[f'gable{i}'] = (tx.siding(rng, wall), (1, 1))
        houses['door'] = (tx.solid((0.35, 0.22, 0.14)), (1, 1))
        houses['chimney'] = (tx.solid((0.5, 0.25, 0.2)), (1, 1))
        houses['tire'] = (tx.solid((0.06, 0.06, 0.06)), (1, 1))
        self.atlas_material('house_atlas', houses)
        # Soft contact shadows (the sun casts none: shadow maps cost more than a frame on the
        # CPU).  Transparent geoms write no depth, so the ground truth stays the ground.
        self.material('shadow', rgba=(0.0, 0.0, 0.0, 0.32), specular=0.0)
        for i, roof in enumerate(self.ROOFS):
            self.material(f'roof{i}', self.texture(f'roof{i}', tx.roof_tiles(rng, roof)),
                          texrepeat=(0.5, 0.5), texuniform=True)
        vegetation = {'bark': (tx.bark(rng), (1, 2))}
        for i, leaf in enumerate(((0.20, 0.38, 0.14), (0.28, 0.42, 0.16), (0.16, 0.30, 0.14))):
            vegetation[f'leaf{i}'] = (tx.foliage(rng, leaf), (2, 2))
        vegetation['needle'] = (tx.foliage(rng, (0.10, 0.22, 0.12)), (2, 4))
        self.atlas_material('vegetation_atlas', vegetation)
        self.material('fence', self.texture('fence', tx.wood_fence(rng)), texrepeat=(0.3, 1.0),
                      texuniform=True)
        # Shiny plain colours (car paint, glass, metal, sign faces): one atlas.
        shiny = {'metal': (tx.solid((0.45, 0.46, 0.48)), (1, 1)),
                 'glass': (tx.solid((0.15, 0.2, 0.26)), (1, 1))}
        for i, color in enumerate(self.CAR_COLORS):
            shiny[f'paint{i}'] = (tx.solid(color), (1, 1))
        for name, color in self.SIGN_COLORS.items():
            shiny[name] = (tx.solid(color), (1, 1))
        self.atlas_material('shiny_atlas', shiny, specular=0.5, shininess=0.6)

    def ground(self) -> None:
        """The collision plane (hidden, group 3) and the lawn drawn as region-textured meshes.

        A plane can only repeat one texture at one period; the mesh tiles near the route
        carry per-region grass variants, rotations and offsets (:mod:`ground_mesh`), the far
        ones one region each (two triangles).
        """
        plane = self.geom('plane', (400.0, 400.0, 20.0), (0.0, -60.0, 0.0), material='grass',
                          collide=True)
        plane.name = 'ground'
        plane.group = 3
        regions = Regions.draw(self.rng('grass regions'), (-400.0, -460.0), (400.0, 340.0),
                               self.GRASS_REGION_M, 1)
        tile = self.GRASS_TILE_M
        far = []
        for r in range(int(800 / tile)):
            for c in range(int(800 / tile)):
                x0, y0 = -400.0 + c * tile, -460.0 + r * tile
                gx, gy = np.meshgrid(np.linspace(x0, x0 + tile, 9), np.linspace(y0, y0 + tile, 9))
                near = float(_distance_to_legs(gx, gy, self.legs).min()) < 60.0
                n = int(tile / self.GRASS_CELL_M) + 1 if near else 2
                xs = np.linspace(x0, x0 + tile, n)
                ys = np.linspace(y0, y0 + tile, n)
                normals = np.zeros((n, n, 3))
                normals[..., 2] = 1.0
                parts = tile_parts(xs, ys, np.zeros((n, n)), normals,
                                   regions if near else None, self.GRASS_PERIOD_M)
                if not near:
                    far.extend(parts)
                    continue
                for part in parts:
                    add_mesh_geom(self.spec, self.body, f'lawn_{r}_{c}', 'lawn', part.verts,
                                  part.normals, part.uvs, part.faces, GROUND_GROUP)
        # Far from the route the lawn is two triangles a tile: one mesh for all of them.
        offsets = np.cumsum([0] + [len(p.verts) for p in far[:-1]])
        add_mesh_geom(self.spec, self.body, 'lawn_far', 'lawn',
                      np.concatenate([p.verts for p in far]),
                      np.concatenate([p.normals for p in far]),
                      np.concatenate([p.uvs for p in far]),
                      np.concatenate([p.faces + o for p, o in zip(far, offsets)]), GROUND_GROUP)

    def roads(self) -> None:
        """Road boxes along each leg (any heading), plus curbed sidewalks cut where roads meet.

        Each road box runs half a road width past both leg ends so the corners are paved
        whatever the car's turn radius.  Sidewalk strips run along both sides and are cut,
        by clipping their centre line against every road rectangle, where another road crosses.
        """
        half = ROAD_WIDTH_M / 2.0
        roads: list[_OrientedRect] = []
        self.material('road', 'road', **_road_material(self.weather))
        pieces = road_pieces(self.rng('road layout'), ROAD_ATLAS_COLUMNS ** 2)
        for i, (a, b) in enumerate(self._road_segments()):
            length = float(np.linalg.norm(b - a)) + ROAD_WIDTH_M
            heading = math.atan2(b[1] - a[1], b[0] - a[0])
            centre = (a + b) / 2.0
            roads.append(_OrientedRect(centre, heading, length / 2.0, half))
            # Legs overlap at the corners: each sits 3 mm above the previous (no z-fighting).
            self.road_strip(pieces, centre, heading, length, 0.02 + 0.003 * i)
            self.occupied.add(roads[-1].bounds())
        side_w = SIDEWALK_WIDTH_M
        layout = self.rng('sidewalk layout')
        for own, (a, b) in enumerate(self._road_segments()):
            length = float(np.linalg.norm(b - a))
            u = (b - a) / length
            n_left = np.array([-u[1], u[0]])
            for side in (-1.0, 1.0):
                start = a + n_left * side * (half + side_w / 2.0)
                spans = [(-half - side_w, length + half + side_w)]
                for other, road in enumerate(roads):
                    if other == own:
                        continue
                    cut = road.clip_line(start, u, pad=side_w / 2.0)
                    if cut is not None:
                        spans = _subtract(spans, cut)
                for s0, s1 in spans:
                    if s1 - s0 < 4.0:  # slivers left between crossing roads
                        continue
                    self.sidewalk_strip(layout, start + u * s0, u, s1 - s0)

    def sidewalk_strip(self, rng: np.random.Generator, start: np.ndarray, u: np.ndarray,
                       length: float) -> None:
        """A curbed sidewalk from ``start`` along unit ``u``: 10 m boxes, each its own slabs.

        One box per strip repeated the texture exactly every 10 m, on both sides of every
        street: what the road atlas fixed for the road (false loops in fog, issue 9).  Each
        10 m box shifts the texture by a random whole number of slabs along and across, so
        the joints run on without a step while the stains and cracks of the slabs do not.
        """
        heading = math.atan2(u[1], u[0])
        base = rng.uniform(0.0, 1.0, 2)
        for t0 in np.arange(0.0, length, SIDEWALK_PERIOD_M):
            t1 = min(t0 + SIDEWALK_PERIOD_M, length)
            shift = rng.integers(SIDEWALK_SLABS, size=2) / SIDEWALK_SLABS
            # Texture u is metres from the box's own end: t0 / period keeps the lattice.
            offset = (base[0] + t0 / SIDEWALK_PERIOD_M + shift[0], base[1] + shift[1])
            c = start + u * (t0 + t1) / 2.0
            box = _OrientedRect(c, heading, (t1 - t0) / 2.0, SIDEWALK_WIDTH_M / 2.0)
            self.geom('box', (box.half_long, box.half_wide, CURB_HEIGHT_M / 2.0),
                      (c[0], c[1], CURB_HEIGHT_M / 2.0), material='sidewalk',
                      quat=_yaw_quat(heading), uv_offset=offset)
            self.occupied.add(box.bounds())

    def road_strip(self, pieces: Iterator[RoadPiece], centre: np.ndarray, heading: float,
                   length: float, top: float) -> None:
        """One leg's road surface: 10 m segments, each the next piece dealt from ``pieces``.

        No piece of the texture repeats at a fixed period along the road (the 20 m texture
        repeat made ORB-SLAM3 close false loops), nor soon (:mod:`road_pieces`: the random
        draws it replaces repeated 32 of 80 segments); each 10 m holds one centre dash of its own
        place and length, so any cut, reversed or mirrored 10 m still joins its neighbours
        (see :func:`textures.centre_dash_mask`).
        """
        along = np.array([math.cos(heading), math.sin(heading)])
        across = np.array([-along[1], along[0]])
        start = centre - along * length / 2.0
        cell = 1.0 / ROAD_ATLAS_COLUMNS
        half_w = ROAD_WIDTH_M / 2.0
        faces = np.array([[0, 1, 2], [0, 2, 3]])
        normals = np.tile([0.0, 0.0, 1.0], (4, 1))
        for s0 in np.arange(0.0, length, ROAD_SEGMENT_M):
            s1 = min(s0 + ROAD_SEGMENT_M, length)
            piece = next(pieces)
            row, col = divmod(piece.variant, ROAD_ATLAS_COLUMNS)
            half, mirror, reverse = piece.half, piece.mirror, piece.reverse
            # Texture v runs along the road: 0..1 of a variant is 2 segments.
            v0 = (row + (half + (s0 % ROAD_SEGMENT_M) / ROAD_SEGMENT_M) / 2.0) * cell
            v1 = v0 + (s1 - s0) / ROAD_SEGMENT_M / 2.0 * cell
            if reverse:
                top_v = (row + (half + 1) / 2.0) * cell
                v0, v1 = top_v - (v0 - (row + half / 2.0) * cell), \
                    top_v - (v1 - (row + half / 2.0) * cell)
            u_right, u_left = col * cell, (col + 1) * cell
            if mirror:
                u_right, u_left = u_left, u_right
            p0, p1 = start + along * s0, start + along * s1
            corners = [p0 - across * half_w, p1 - across * half_w, p1 + across * half_w,
                       p0 + across * half_w]
            verts = np.array([[c[0], c[1], top] for c in corners])
            uvs = np.array([[u_right, v0], [u_right, v1], [u_left, v1], [u_left, v0]])
            self.batch.triangles('road', verts, normals, uvs, faces)

    def _road_segments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The legs as paved: a last leg that runs back onto the first ends where it begins.

        The route closes its loop on the first road (the car stops in its right lane); two
        overlapping road boxes there would show two sets of lane markings.
        """
        segments = list(self.legs)
        a, b = segments[-1]
        first_a, first_b = segments[0]
        u = (b - a) / np.linalg.norm(b - a)
        first = _OrientedRect((first_a + first_b) / 2.0,
                              math.atan2(*(first_b - first_a)[::-1]),
                              float(np.linalg.norm(first_b - first_a)) / 2.0 + ROAD_WIDTH_M / 2,
                              ROAD_WIDTH_M / 2.0)
        cut = first.clip_line(a, u)
        if cut is not None and 0.0 < cut[0] < np.linalg.norm(b - a):
            segments[-1] = (a, a + u * max(cut[0] - ROAD_WIDTH_M / 2.0, 1.0))
        return segments

    def _frontage(self, step: float):
        """(x, y, yaw_facing_road, side, leg) slots along both sides of every leg."""
        for li, (a, b) in enumerate(self.legs):
            d = b - a
            length = float(np.linalg.norm(d))
            u = d / length
            n_left = np.array([-u[1], u[0]])
            for side in (1.0, -1.0):
                normal = n_left * side
                yaw = math.atan2(-normal[1], -normal[0])  # facing the road
                for s in np.arange(step / 2.0, length, step):
                    p = a + u * s
                    yield p, normal, yaw, li

    def houses(self) -> None:
        rng = self.rng('houses')
        # Texture offsets of roofs and fences from their own stream (the layout's stays put):
        # no two roofs or fences show the same texels at the same place.
        shift = self.rng('house texture offsets')
        count = 0
        for p, normal, yaw, _ in self._frontage(21.0):
            if rng.uniform() < 0.12:
                continue
            w = rng.uniform(9.0, 14.0)    # along the road
            depth = rng.uniform(8.0, 11.0)
            bungalow = rng.uniform() < 0.3
            wall_h = rng.uniform(3.0, 3.6) if bungalow else rng.uniform(5.0, 6.8)
            setback = rng.uniform(14.0, 20.0)
            jitter = rng.uniform(-2.0, 2.0)
            tangent = np.array([normal[1], -normal[0]])
            c = p + normal * (setback + depth / 2.0) + tangent * jitter
            along_x = abs(normal[1]) > 0.5
            hx, hy = (w / 2, depth / 2) if along_x else (depth / 2, w / 2)
            foot = _rect(c[0], c[1], hx + 1.0, hy + 1.0)
            if not self.occupied.free(foot, margin=1.5):
                continue
            self.occupied.add(foot)
            count += 1
            colour = int(rng.integers(len(self.WALLS)))
            variant = colour * self.FACADE_VARIANTS + int(rng.integers(self.FACADE_VARIANTS))
            facade = f'bungalow{variant}' if bungalow else f'facade{variant}'
            roof = f'roof{int(rng.integers(len(self.ROOFS)))}'
            q = _yaw_quat(yaw)
            # Local house frame: x towards the road (front), y along the road.
            self.geom('box', (depth / 2, w / 2, wall_h / 2), (c[0], c[1], wall_h / 2),
                      material=facade, quat=q)
            pitch = rng.uniform(0.45, 0.65)
            rise = depth / 2 * math.tan(pitch)
            slab = depth / 2 / math.cos(pitch) + 0.4
            for s in (-1.0, 1.0):
                off = np.array([math.cos(yaw), math.sin(yaw)]) * (s * depth / 4)
                tilt = [math.cos(s * pitch / 2), 0.0, math.sin(s * pitch / 2), 0.0]
                self.geom('box', (slab / 2, w / 2 + 0.4, 0.12),
                          (c[0] + off[0], c[1] + off[1], wall_h + rise / 2),
                          material=roof, quat=_quat_mul(q, tilt),
                          uv_offset=tuple(shift.uniform(0.0, 1.0, 2)))
            # Gable fill under the roof: two stepped boxes that stay inside the roof triangle
            # (at half-width a the roof is rise * (1 - 2a / depth) above the eaves).
            for frac_lo, frac_hi, half_w in ((0.0, 0.48, depth / 4), (0.48, 0.72, depth / 8)):
                self.geom('box', (half_w, w / 2 - 0.05, rise * (frac_hi - frac_lo) / 2),
                          (c[0], c[1], wall_h + rise * (frac_lo + frac_hi) / 2),
                          material=f'gable{colour}', quat=q)
            front = c + np.array([math.cos(yaw), math.sin(yaw)]) * (depth / 2 + 0.02)
            side = np.array([-math.sin(yaw), math.cos(yaw)]) * rng.uniform(-w / 4, w / 4)
            self.geom('box', (0.05, 0.55, 1.1), (front[0] + side[0], front[1] + side[1], 1.1),
                      material='door', quat=q)
            # Concrete path from the sidewalk to the door.
            walk_from = ROAD_WIDTH_M / 2.0 + SIDEWALK_WIDTH_M
            walk_len = setback - walk_from
            if walk_len > 1.0:
                mid = p + normal * (walk_from + walk_len / 2.0) + tangent * jitter + side
                self.geom('box', (walk_len / 2.0, 0.7, 0.02), (mid[0], mid[1], 0.02),
                          material='sidewalk', quat=q)
            if rng.uniform() < 0.5:
                cx = c + np.array([-math.sin(yaw), math.cos(yaw)]) * (w / 2 - 1.5)
                self.geom('box', (0.5, 0.5, 1.2), (cx[0], cx[1], wall_h + rise * 0.8),
                          material='chimney', quat=q)
            # Fence along the back of the lot.
            back = c - np.array([math.cos(yaw), math.sin(yaw)]) * (depth / 2 + rng.uniform(4, 8))
            self.geom('box', (0.05, w / 2 + 3.0, 0.7), (back[0], back[1], 0.7),
                      material='fence', quat=q, uv_offset=tuple(shift.uniform(0.0, 1.0, 2)))
            # A garden tree beside most houses.
            if rng.uniform() < 0.6:
                t = c + np.array([-math.sin(yaw), math.cos(yaw)]) * (w / 2 + 3.0) + \
                    np.array([math.cos(yaw), math.sin(yaw)]) * rng.uniform(0, depth / 2)
                self.tree(rng, t, rng.uniform(5.0, 8.0))
        self.house_count = count

    def tree(self, rng: np.random.Generator, p: np.ndarray, h: float, z0: float = 0.0) -> None:
        """A broadleaf tree of its own shape: crown proportions, height and extra crowns drawn.

        In fog the crowns' outlines are much of what ORB still finds; one stamped shape (a
        crown of fixed proportions, 60 % with one more on top) let two trees far apart look
        like one (urban_fog_75, 2026-12-21, with the parked car in front of each: see
        :meth:`car`).
        """
        trunk_h = h * rng.uniform(0.35, 0.55)
        self.contact_shadow(p, h * 0.3, trunk_h + h * 0.25, z0)
        self.geom('cylinder', (0.18 * h / 6, trunk_h / 2), (p[0], p[1], z0 + trunk_h / 2),
                  material='bark')
        leaf = f'leaf{int(rng.integers(3))}'
        r = h * 0.32
        size = r * np.array([rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2), rng.uniform(0.9, 1.45)])
        self.geom('ellipsoid', tuple(size), (p[0], p[1], z0 + trunk_h + size[2] * 0.7),
                  material=leaf, quat=_yaw_quat(rng.uniform(0, 6.28)))
        for _ in range(int(rng.choice(3, p=(0.35, 0.45, 0.2)))):
            off = rng.uniform(-0.6, 0.6, 2) * r
            k = rng.uniform(0.5, 0.8)
            self.geom('ellipsoid', (r * k, r * k * rng.uniform(0.8, 1.2), r * k * 1.15),
                      (p[0] + off[0], p[1] + off[1], z0 + trunk_h + r * rng.uniform(1.0, 1.7)),
                      material=leaf, quat=_yaw_quat(rng.uniform(0, 6.28)))

    def contact_shadow(self, p: np.ndarray, radius: float, height: float, z0: float) -> None:
        """A dark translucent disc on the ground where the sun would drop an object's shadow."""
        shift = height * SUN_DIRECTION[:2] / -SUN_DIRECTION[2]
        self.geom('cylinder', (radius, 0.002, 0), (p[0] + shift[0], p[1] + shift[1], z0 + 0.015),
                  material='shadow')

    def street_furniture(self) -> None:
        """Parked cars, street lights, signs and street trees along the curbs.

        One item at most per 9 m slot, anywhere in its middle 7 m: on the slots' centres (as
        until 2026-12-21) the trees, lights and signs of a street stood on one 9 m lattice at
        fixed distances from the kerb, and in fog, where they are most of what the cameras
        still see, two views of one street far apart matched as one place: ORB-SLAM3 closed a
        false loop in 3 of 5 runs over urban_fog_75's first 1500 frames (one dated at frame
        1437, the nearest earlier place 100 m back), and in 0 of 4 off the lattice.
        """
        rng = self.rng('street')
        half = ROAD_WIDTH_M / 2.0
        for p, normal, yaw, li in self._frontage(STREET_SLOT_M):
            r = rng.uniform()
            tangent = np.array([normal[1], -normal[0]])
            p = p + tangent * rng.uniform(-STREET_JITTER_M, STREET_JITTER_M)
            if r < 0.15:   # parked car on the road edge, clear of the driving lane
                c = p + normal * (half - 1.1)
                if _distance_to_corner(c, self.legs) < 18.0:
                    continue
                self.car(rng, c, math.atan2(tangent[1], tangent[0]))
            elif r < 0.26:  # street light at the kerb
                self.street_light(p + normal * (half + 0.6), yaw)
            elif r < 0.33:  # road sign
                c = p + normal * (half + 1.2)
                self.sign(rng, c, yaw)
            elif r < 0.55:  # street tree on the lawn strip
                c = p + normal * (half + SIDEWALK_WIDTH_M + 2.0)
                if self.occupied.free(_rect(c[0], c[1], 1.0, 1.0)):
                    self.tree(rng, c, rng.uniform(6.0, 10.0))
            elif r < 0.62:  # hedge / low wall
                c = p + normal * (half + SIDEWALK_WIDTH_M + 1.0)
                q = _yaw_quat(yaw)
                self.geom('box', (0.5, 3.0, 0.5), (c[0], c[1], 0.5), material='leaf1', quat=q)

    def car(self, rng: np.random.Generator, c: np.ndarray, heading: float) -> None:
        """A parked car of its own size and shape (body, cabin, wheelbase, height drawn).

        The edges of the car nearest the kerb are the densest ORB features left in fog, and
        stamped copies of one car (seven paints) gave ORB-SLAM3 a rigid match between two
        places: in urban_fog_75 (whole route, 2026-12-21) it closed a false loop at frame 799
        between two grey cars 54 m apart on one street, each with a tree behind it.
        """
        paint = f'paint{int(rng.integers(len(self.CAR_COLORS)))}'
        q = _yaw_quat(heading)
        half_l, half_w = rng.uniform(1.9, 2.5), rng.uniform(0.82, 0.95)
        half_h, clearance = rng.uniform(0.3, 0.45), rng.uniform(0.3, 0.4)
        self.geom('box', (half_l + 0.2, half_w + 0.15, 0.002),
                  (c[0] + 0.25, c[1] + 0.2, 0.036), material='shadow', quat=q)
        self.geom('box', (half_l, half_w, half_h), (c[0], c[1], clearance + half_h),
                  material=paint, quat=q)
        fwd = np.array([math.cos(heading), math.sin(heading)])
        cab = c + fwd * rng.uniform(-0.35, 0.15) * half_l
        cab_h = rng.uniform(0.26, 0.4)
        self.geom('box', (half_l * rng.uniform(0.45, 0.65), half_w - rng.uniform(0.05, 0.12),
                          cab_h), (cab[0], cab[1], clearance + 2 * half_h + cab_h - 0.04),
                  material='glass', quat=q)
        wheel_r, axle_at = rng.uniform(0.32, 0.4), half_l - rng.uniform(0.6, 0.85)
        for s in (-axle_at, axle_at):
            w = c + fwd * s
            axle = _quat_mul(q, [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])
            self.geom('cylinder', (wheel_r, half_w + 0.05, 0), (w[0], w[1], wheel_r),
                      material='tire', quat=axle)

    def street_light(self, c: np.ndarray, yaw: float) -> None:
        self.geom('cylinder', (0.09, 3.5, 0), (c[0], c[1], 3.5), material='metal')
        arm = c + np.array([math.cos(yaw), math.sin(yaw)]) * 0.9
        self.geom('box', (1.0, 0.12, 0.08), (arm[0], arm[1], 7.0), material='metal',
                  quat=_yaw_quat(yaw))

    def sign(self, rng: np.random.Generator, c: np.ndarray, yaw: float) -> None:
        self.geom('cylinder', (0.04, 1.2, 0), (c[0], c[1], 1.2), material='metal')
        kind = int(rng.integers(3))
        face = _quat_mul(_yaw_quat(yaw), [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0])
        if kind == 0:      # stop sign: red octagon-ish disc
            self.geom('cylinder', (0.38, 0.02, 0), (c[0], c[1], 2.6), material='sign_red',
                      quat=face)
        elif kind == 1:    # speed limit: white plate with black frame
            self.geom('box', (0.03, 0.3, 0.4), (c[0], c[1], 2.6), material='sign_white',
                      quat=_yaw_quat(yaw))
            self.geom('box', (0.02, 0.33, 0.43), (c[0], c[1], 2.6), material='sign_black',
                      quat=_yaw_quat(yaw))
        else:              # warning diamond: yellow
            diamond = _quat_mul(_yaw_quat(yaw),
                                [math.cos(math.pi / 8), math.sin(math.pi / 8), 0.0, 0.0])
            self.geom('box', (0.03, 0.32, 0.32), (c[0], c[1], 2.6), material='sign_yellow',
                      quat=diamond)

    def forest_ring(self) -> None:
        """Dense tree crowns on a ring around the block: the edge of AirSimNH."""
        rng = self.rng('forest')
        xs = [p[0] for leg in self.legs for p in leg]
        ys = [p[1] for leg in self.legs for p in leg]
        x0, x1 = min(xs) - 70.0, max(xs) + 70.0
        y0, y1 = min(ys) - 70.0, max(ys) + 70.0
        for row in range(2):
            inset = row * 9.0
            edges = (((x0 - inset, y0 - inset), (x1 + inset, y0 - inset)),
                     ((x1 + inset, y0 - inset), (x1 + inset, y1 + inset)),
                     ((x1 + inset, y1 + inset), (x0 - inset, y1 + inset)),
                     ((x0 - inset, y1 + inset), (x0 - inset, y0 - inset)))
            for a, b in edges:
                a, b = np.array(a), np.array(b)
                n = int(np.linalg.norm(b - a) / 9.0)
                for t in (np.arange(n) + rng.uniform(0, 1, n)) / n:
                    p = a + (b - a) * t
                    if rng.uniform() < 0.4:   # conifer: tall, narrow, dark
                        h = rng.uniform(16.0, 24.0)
                        r = rng.uniform(2.8, 3.8)
                        material = 'needle'
                    else:                     # broadleaf crown
                        h = rng.uniform(12.0, 20.0)
                        r = rng.uniform(5.0, 7.0)
                        material = f'leaf{int(rng.integers(3))}'
                    self.geom('ellipsoid', (r, r, h / 2), (p[0], p[1], h / 2 + 1.0),
                              material=material, quat=_yaw_quat(rng.uniform(0, 6.28)))


@dataclass(frozen=True)
class _OrientedRect:
    """A rectangle on the ground: centre, heading of its long axis, half sizes."""

    centre: np.ndarray
    heading: float
    half_long: float
    half_wide: float

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.heading), math.sin(self.heading)
        return np.array([c, s]), np.array([-s, c])

    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box (x0, y0, x1, y1)."""
        along, across = self.axes()
        ext = np.abs(along) * self.half_long + np.abs(across) * self.half_wide
        return (self.centre[0] - ext[0], self.centre[1] - ext[1],
                self.centre[0] + ext[0], self.centre[1] + ext[1])

    def clip_line(self, p0: np.ndarray, u: np.ndarray,
                  pad: float = 0.0) -> tuple[float, float] | None:
        """Interval of s where p0 + s u lies inside the rectangle grown by ``pad`` (slabs)."""
        lo, hi = -np.inf, np.inf
        rel = p0 - self.centre
        for axis, half in zip(self.axes(), (self.half_long + pad, self.half_wide + pad)):
            q0, dq = float(rel @ axis), float(u @ axis)
            if abs(dq) < 1e-12:
                if abs(q0) > half:
                    return None
                continue
            t0, t1 = sorted(((-half - q0) / dq, (half - q0) / dq))
            lo, hi = max(lo, t0), min(hi, t1)
        return (lo, hi) if lo < hi else None


def _subtract(pieces: list[tuple[float, float]],
              cut: tuple[float, float]) -> list[tuple[float, float]]:
    """Intervals ``pieces`` minus the interval ``cut``."""
    out = []
    for s0, s1 in pieces:
        if cut[1] <= s0 or cut[0] >= s1:
            out.append((s0, s1))
            continue
        if cut[0] > s0:
            out.append((s0, cut[0]))
        if cut[1] < s1:
            out.append((cut[1], s1))
    return out


def _chord_excess(block: np.ndarray, step: int) -> float:
    """Largest rise (m) of a tile's subsampled edges above its full-resolution edges.

    Edges are subsampled by ``step`` and interpolated linearly between kept samples, as MuJoCo
    draws a coarser heightfield; lowering the coarse tile by this much hides the seam.
    """
    n = block.shape[0]
    full = np.arange(n)
    kept = full[::step]
    worst = 0.0
    for edge in (block[0], block[-1], block[:, 0], block[:, -1]):
        chord = np.interp(full, kept, edge[::step])
        worst = max(worst, float((chord - edge).max()))
    return worst


def _waves(x: np.ndarray, y: np.ndarray, lam: np.ndarray, ang: np.ndarray, phase: np.ndarray,
           amp: np.ndarray) -> np.ndarray:
    """Sum of plane sine waves: long rolling hills with a bounded slope."""
    out = np.zeros(np.broadcast(x, y).shape)
    for k in range(lam.size):
        arg = 2 * math.pi / lam[k] * (x * math.cos(ang[k]) + y * math.sin(ang[k]))
        out += amp[k] * np.sin(arg + phase[k])
    return out


def _distance_to_corner(p: np.ndarray, legs_flu) -> float:
    return min(float(np.linalg.norm(p - a)) for a, _ in legs_flu)


# --------------------------------------------------------------------------------------------
# Terrain


class _TerrainBuilder(_Builder):
    """Hills (collision heightfield, drawn as LOD meshes), a drivable corridor, mountains."""

    name = 'terrain'
    extent_m = 800.0
    TILES = 8                  # collision heightfield tiles per side
    TILE_SAMPLES = 65          # per collision tile edge, shared with neighbours
    VIS_TILES = 16             # visual mesh tiles per side (45 m)
    HALF_SIZE_M = 360.0        # terrain square half size
    CENTER_FLU = (-12.0, -41.0)
    ROUTE_RANGE_M = 22.0       # target height range along the route
    MAX_ROUTE_SLOPE = math.radians(9.0)
    #: Tile-centre distances where the visual mesh resolution halves (1.4, 2.8, 5.6, 11 m).
    LOD_SWITCH_M = (50.0, 110.0, 230.0)
    #: Rocks under 0.7 m are details: drawn within the first LOD band (50 m, ~5 px there).
    DETAIL_RADIUS_M = 0.7
    GROUND_VARIANTS = 4
    GROUND_PERIOD_M = 22.5     # metres per ground texture repeat (1024 px: 2.2 cm a texel)
    REGION_SPACING_M = 16.0    # texture regions are about this wide
    MOUNTAIN_LEVEL = 2         # the fixed level of detail of the mountain ring

    def build(self) -> WorldSpec:
        self.setup_visual((0.34, 0.54, 0.84), (0.80, 0.86, 0.92))
        self.legs = _legs_flu(TERRAIN_LEGS_NED)
        rng = self.rng('materials')
        # Mesh ground: texture coordinates carry the repeat (static_mesh convention).
        for i, img in enumerate(tx.terrain_ground_variants(rng, 1024, self.GROUND_VARIANTS)):
            self.material(f'ground{i}', self.texture(f'ground{i}', img), specular=0.02)
        self.material('mountain', self.texture('mountain', tx.mountain(rng, 512)),
                      specular=0.02)
        self.material('rock', self.texture('rock', tx.rock(rng, 256)), texrepeat=(1, 1))
        self.material('bark', self.texture('bark', tx.bark(rng)), texrepeat=(1, 2))
        self.material('leaf', self.texture('leaf', tx.foliage(rng, (0.18, 0.34, 0.14))),
                      texrepeat=(2, 2))
        self.material('needle', self.texture('needle', tx.foliage(rng, (0.10, 0.22, 0.12))),
                      texrepeat=(2, 4))
        self.heights()
        self.tiles()
        self.props()
        self.finish_static()
        return WorldSpec(self.name, self.spec, self.extent_m, self.seed, self.weather,
                         TERRAIN_LEGS_NED, self.contents, self.height_at)

    # Height field --------------------------------------------------------------------------
    def heights(self) -> None:
        n = self.TILES * (self.TILE_SAMPLES - 1) + 1
        self.n = n
        cx, cy = self.CENTER_FLU
        self.xs = cx + np.linspace(-self.HALF_SIZE_M, self.HALF_SIZE_M, n)
        self.ys = cy + np.linspace(-self.HALF_SIZE_M, self.HALF_SIZE_M, n)
        gx, gy = np.meshgrid(self.xs, self.ys)  # [row=y, col=x]
        rng = self.rng('heights')

        route_pts = self._route_samples(2.0)
        step = np.linalg.norm(np.diff(route_pts, axis=0), axis=1)
        best = None
        for _ in range(64):  # deterministic: draws from the seeded stream until one fits
            params = (rng.uniform(280.0, 650.0, 5), rng.uniform(0.0, math.pi, 5),
                      rng.uniform(0.0, 2.0 * math.pi, 5), rng.uniform(0.6, 1.0, 5))
            along = _waves(route_pts[:, 0], route_pts[:, 1], *params)
            slope = np.abs(np.diff(along)) / np.maximum(step, 1e-6)
            scale = min(self.ROUTE_RANGE_M / max(np.ptp(along), 1e-6),
                        math.tan(self.MAX_ROUTE_SLOPE) / max(slope.max(), 1e-9))
            achieved = float(np.ptp(along) * scale)
            if best is None or achieved > best[0]:
                best = (achieved, params, scale)
            if achieved >= self.ROUTE_RANGE_M - 1e-6:
                break
        _, params, scale = best
        low = _waves(gx, gy, *params)
        low *= scale
        # Rolling detail away from the corridor, mountains at the boundary.
        rough = (tx.fbm(np.random.default_rng(rng.integers(1 << 32)), n - 1, beta=3.0)
                 .astype(float))
        rough = np.pad(rough, ((0, 1), (0, 1)), mode='wrap') * 24.0 - 12.0
        dist = _distance_to_legs(gx, gy, self.legs)
        corridor = tx.smoothstep(10.0, 35.0, dist)
        box_d = self._box_distance(gx, gy)
        ridge = tx.fbm(np.random.default_rng(rng.integers(1 << 32)), n - 1, beta=3.2)
        ridge = np.pad(ridge, ((0, 1), (0, 1)), mode='wrap').astype(float)
        mountains = tx.smoothstep(60.0, 220.0, box_d) * (25.0 + 110.0 * ridge)
        # Metre-scale bumps at the sample spacing are lost by the coarse LOD tiles (and read
        # as noise, not hills): low-pass the relief; fine detail is the texture's job.
        relief = cv2.GaussianBlur(corridor * rough + mountains, (0, 0), 2.0,
                                  borderType=cv2.BORDER_REPLICATE)
        self.grid = low + relief
        self.grid = self.grid - float(self.height_at(np.array([0.0]), np.array([0.0]))[0])

    def _box_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m) outside the route's bounding box: where the mountain ring rises."""
        xs_r = [p[0] for leg in self.legs for p in leg]
        ys_r = [p[1] for leg in self.legs for p in leg]
        dx = np.maximum(np.maximum(min(xs_r) - x, x - max(xs_r)), 0.0)
        dy = np.maximum(np.maximum(min(ys_r) - y, y - max(ys_r)), 0.0)
        return np.hypot(dx, dy)

    def _route_samples(self, step_m: float) -> np.ndarray:
        pts = []
        for a, b in self.legs:
            n = max(2, int(np.linalg.norm(b - a) / step_m))
            pts.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
        return np.concatenate(pts)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear height of the sample grid at FLU (x, y) (clamped at the border)."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        d = self.xs[1] - self.xs[0]
        fx = np.clip((x - self.xs[0]) / d, 0, self.n - 1 - 1e-9)
        fy = np.clip((y - self.ys[0]) / d, 0, self.n - 1 - 1e-9)
        i = fy.astype(int)
        j = fx.astype(int)
        ty = fy - i
        tx_ = fx - j
        g = self.grid
        return ((g[i, j] * (1 - tx_) + g[i, j + 1] * tx_) * (1 - ty) +
                (g[i + 1, j] * (1 - tx_) + g[i + 1, j + 1] * tx_) * ty)

    def tiles(self) -> None:
        """Collision heightfields plus visual ground meshes in 16 x 16 tiles, four LODs each.

        Only the 8 x 8 full-resolution heightfields collide; they sit in geom group 3, which
        renderers hide by default, and the ground is *drawn* as meshes: a mesh carries
        texture coordinates, so each ground region gets its own texture variant, rotation
        and offset (:mod:`ground_mesh`: no 22.5 m period for place recognition to lock on)
        and its triangles follow the same samples as the heightfield.

        A CPU rasteriser pays per triangle: the renderer switches each tile's meshes by
        camera distance (culling.LOD_*), so only the tiles around the car are drawn at 1.4 m
        spacing.  Where levels meet, a coarse edge is a chord of the fine one; each coarse
        level is lowered by the largest chord excess of its level over all tiles (plus the
        finer level's drop), so the nearer, finer tile always overlaps the seam from the
        camera's side while same-level neighbours stay flush, and every tile hangs a skirt
        so a seam never shows the sky.
        """
        s = self.TILE_SAMPLES - 1
        tile_m = 2 * self.HALF_SIZE_M / self.TILES
        for r in range(self.TILES):
            for c in range(self.TILES):
                block = self.grid[r * s:(r + 1) * s + 1, c * s:(c + 1) * s + 1]
                lo = float(block.min())
                span = max(float(block.max()) - lo, 0.05)
                name = f'tile_{r}_{c}'
                hf = self.spec.add_hfield(name=name, nrow=block.shape[0], ncol=block.shape[1],
                                          size=[tile_m / 2, tile_m / 2, span, 1.0])
                hf.userdata = ((block - lo) / span).astype(np.float32).ravel().tolist()
                g = self.geom('hfield', (0, 0, 0), (self.xs[c * s] + tile_m / 2,
                                                    self.ys[r * s] + tile_m / 2, lo),
                              hfieldname=name, collide=True)
                g.name = name
                g.group = 3
        sv = (self.n - 1) // self.VIS_TILES
        blocks = [[self.grid[r * sv:(r + 1) * sv + 1, c * sv:(c + 1) * sv + 1]
                   for c in range(self.VIS_TILES)] for r in range(self.VIS_TILES)]
        drops = [0.0]
        for level in range(1, len(self.LOD_SWITCH_M) + 1):
            excess = max(_chord_excess(b, 2 ** level) for row in blocks for b in row)
            drops.append(drops[-1] + excess + 0.02)
        self.lod_drops_m = tuple(drops)
        self.spec.add_numeric(name=LOD_SWITCH_NUMERIC, data=list(self.LOD_SWITCH_M),
                              size=len(self.LOD_SWITCH_M))
        normals = grid_normals(self.xs, self.ys, self.grid)
        regions = Regions.draw(self.rng('ground regions'), (self.xs[0], self.ys[0]),
                               (self.xs[-1], self.ys[-1]), self.REGION_SPACING_M,
                               self.GROUND_VARIANTS)
        vis_m = 2 * self.HALF_SIZE_M / self.VIS_TILES
        mountains: dict[tuple[int, int], list] = {}
        for r in range(self.VIS_TILES):
            for c in range(self.VIS_TILES):
                rows = slice(r * sv, (r + 1) * sv + 1)
                cols = slice(c * sv, (c + 1) * sv + 1)
                centre = (self.xs[c * sv] + vis_m / 2, self.ys[r * sv] + vis_m / 2)
                # Mountain tiles are never nearer than ~80 m: one fixed level, merged 2 x 2
                # (draw calls, not triangles, are what they would cost).
                mountain = self._box_distance(*centre) > 110.0
                for level, drop in enumerate(drops):
                    if mountain and level != self.MOUNTAIN_LEVEL:
                        continue
                    k = 2 ** level
                    xs, ys = self.xs[cols][::k], self.ys[rows][::k]
                    z = self.grid[rows, cols][::k, ::k] - drop
                    parts = tile_parts(xs, ys, z, normals[rows, cols][::k, ::k],
                                       None if mountain else regions,
                                       2 * self.GROUND_PERIOD_M if mountain
                                       else self.GROUND_PERIOD_M,
                                       skirt_m=drops[-1] - drop + 0.5, single=level > 0)
                    if mountain:
                        mountains.setdefault((r // 2, c // 2), []).extend(parts)
                        continue
                    for part in parts:
                        add_mesh_geom(self.spec, self.body,
                                      lod_name(f'ground_{r}_{c}_v{part.variant}', level),
                                      f'ground{part.variant}', part.verts, part.normals,
                                      part.uvs, part.faces, GROUND_GROUP)
        for (r, c), parts in sorted(mountains.items()):
            offsets = np.cumsum([0] + [len(p.verts) for p in parts[:-1]])
            add_mesh_geom(self.spec, self.body, f'mountain_{r}_{c}', 'mountain',
                          np.concatenate([p.verts for p in parts]),
                          np.concatenate([p.normals for p in parts]),
                          np.concatenate([p.uvs for p in parts]),
                          np.concatenate([p.faces + o for p, o in zip(parts, offsets)]),
                          GROUND_GROUP)

    def props(self) -> None:
        """Rocks and a few trees, kept off the drivable corridor."""
        rng = self.rng('props')
        placed = 0
        while placed < 70:
            x = rng.uniform(-200, 170)
            y = rng.uniform(-170, 80)
            clearance = float(_distance_to_legs(np.array(x), np.array(y), self.legs))
            z = float(self.height_at(np.array([x]), np.array([y]))[0])
            r = rng.uniform(0.4, 2.5) if rng.uniform() < 0.85 else rng.uniform(3.0, 6.0)
            if clearance < 8.0 + r:  # the car drives up to ~3 m off the centre line
                continue
            sq = rng.uniform(0.5, 0.9)
            self.geom('ellipsoid', (r, r * rng.uniform(0.6, 1.0), r * sq),
                      (x, y, z + r * sq * 0.3), material='rock',
                      quat=_yaw_quat(rng.uniform(0, 6.28)))
            placed += 1
        trees = 0
        while trees < 24:
            x = rng.uniform(-200, 170)
            y = rng.uniform(-170, 80)
            if _distance_to_legs(np.array(x), np.array(y), self.legs) < 12.0:
                continue
            z = float(self.height_at(np.array([x]), np.array([y]))[0])
            self.field_tree(rng, x, y, z, rng.uniform(6.0, 11.0))
            trees += 1

    def field_tree(self, rng: np.random.Generator, x: float, y: float, z: float,
                   h: float) -> None:
        """A lone conifer or broadleaf of its own shape: tiers or crowns, each drawn.

        In fog a tree is a grey silhouette; two stamped shapes (one ellipsoid per tree, fixed
        proportions, scaled by height) let ORB-SLAM3 take trees 600 m apart for one place
        (terrain_fog_50, 2026-12-21: a false merge, 7-8 inliers between the two views, all on
        tree outlines; ``scripts/place_matches``).
        """
        # The trunk reaches 2 m into the ground: far LOD tiles sit up to 1.6 m lower.
        self.geom('cylinder', (0.25 * rng.uniform(0.8, 1.25), h * 0.25 + 1.0, 0),
                  (x, y, z + h * 0.25 - 1.0), material='bark')
        if rng.uniform() < 0.5:   # conifer: 1-3 tiers, narrowing upwards
            base = h * rng.uniform(0.35, 0.5)
            for k in range(int(rng.integers(1, 4))):
                width = h * rng.uniform(0.1, 0.18) * (1.0 - 0.22 * k)
                half = h * rng.uniform(0.2, 0.42) / (1.0 + 0.35 * k)
                off = rng.uniform(-0.25, 0.25, 2)
                self.geom('ellipsoid', (width * rng.uniform(0.8, 1.2), width, half),
                          (x + off[0], y + off[1], z + base + half),
                          material='needle', quat=_yaw_quat(rng.uniform(0, 6.28)))
                base += half * rng.uniform(0.8, 1.3)
        else:                     # broadleaf: a crown of drawn proportions, 0-2 more
            r = h * rng.uniform(0.22, 0.32)
            size = r * np.array([rng.uniform(0.8, 1.25), rng.uniform(0.8, 1.25),
                                 rng.uniform(0.85, 1.4)])
            self.geom('ellipsoid', tuple(size), (x, y, z + h * rng.uniform(0.5, 0.66)),
                      material='leaf', quat=_yaw_quat(rng.uniform(0, 6.28)))
            for _ in range(int(rng.choice(3, p=(0.35, 0.45, 0.2)))):
                off = rng.uniform(-0.7, 0.7, 2) * r
                k = rng.uniform(0.45, 0.8)
                self.geom('ellipsoid', (r * k, r * k * rng.uniform(0.8, 1.2), r * k * 1.1),
                          (x + off[0], y + off[1], z + h * rng.uniform(0.55, 0.8)),
                          material='leaf', quat=_yaw_quat(rng.uniform(0, 6.28)))
