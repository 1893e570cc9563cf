"""Rain, dust and snow drawn through a few MuJoCo skins instead of one geom per particle.

Why: on llvmpipe each drawn geom costs ~13-16 us per camera whatever its size, and MuJoCo
draws every translucent geom twice; heavy weather puts ~240 particles in each camera, 6-8 ms
of CPU per stereo pair (docs/weather.md, "Where a heavy weather frame's CPU goes").  A skin is
one draw call for all of them: ``mjr_render`` re-sends ``scene.skinvert`` / ``skinnormal`` to
its vertex buffers every frame without rebuilding anything, so the particle hook writes each
camera's visible particles as triangles into those arrays after ``mjv_updateScene`` and
appends one skin geom per skin it filled.

Every world of :func:`~vslam_weather_ros.sim.world.build_world` carries the skins (a weather
switched on at run time needs no new model), in :data:`SKIN_GROUP`, a skin group the renderer
does not show: ``mjv_updateScene`` adds no geom for them, so a frame without particles draws
exactly what it drew before the skins existed.

What a skin cannot do, and how that is met:

* one colour per skin: rain drops have their own transparency, so rain has
  :data:`RAIN_ALPHA_BINS` skins and each drop goes to the one of its alpha quantile; leaves
  keep a colour per leaf and stay geoms (60 boxes at most, cheap);
* skins are lit, MuJoCo's lines are not: a streak's quad gets normals facing away from every
  light (no diffuse, no specular), emission 1 and its colour divided by 1 + the lights'
  ambient, which is the unlit colour again (:func:`unlit_style`);
* a line is ``w`` pixels wide on screen whatever its depth: the quad faces the camera and is
  ``w`` pixels wide at the streak's depth (:func:`streak_quads`);
* a sphere is a display list of a few hundred triangles: a flake is an icosahedron with the
  sphere's mean projected area (Cauchy: a convex body's mean shadow is a quarter of its
  surface) and radial normals, so it shades like the sphere it replaces.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import mujoco
import numpy as np

#: Skin group of the particle skins; MjvOption shows groups 0-2 only (mjv_defaultOption).
SKIN_GROUP = 5
#: Transparency levels of rain (each drop's alpha is drawn from a range, particles.py).
RAIN_ALPHA_BINS = 4


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosahedron: vertices (12, 3) on the unit sphere, outward-wound faces (20, 3)."""
    g = (1.0 + math.sqrt(5.0)) / 2.0
    verts = np.array([(-1, g, 0), (1, g, 0), (-1, -g, 0), (1, -g, 0), (0, -1, g), (0, 1, g),
                      (0, -1, -g), (0, 1, -g), (g, 0, -1), (g, 0, 1), (-g, 0, -1), (-g, 0, 1)],
                     float)
    verts /= np.linalg.norm(verts, axis=1, keepdims=True)
    faces = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9),
                      (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2),
                      (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
                      (8, 6, 7), (9, 8, 1)], np.int32)
    return verts, faces


ICOSA_UNIT, ICOSA_FACES = _icosahedron()
_ICOSA_EDGE = 4.0 / math.sqrt(10.0 + 2.0 * math.sqrt(5.0))  # edge of the unit icosahedron
#: Circumradius of the icosahedron whose mean projected area (surface / 4) is a unit sphere's.
ICOSA_RADIUS = math.sqrt(math.pi / (5.0 * math.sqrt(3.0) * _ICOSA_EDGE ** 2 / 4.0))
#: A streak's quad: corners 0-3 around the rectangle, two triangles facing the camera.
QUAD_FACES = np.array([(0, 1, 2), (0, 2, 3)], np.int32)


@dataclass(frozen=True)
class SkinLayout:
    """The skins of one particle kind: how many, how many particles each, their triangles."""

    kind: str
    bins: int
    capacity: int
    faces: np.ndarray  # (F, 3) triangles of one particle, indices into its own vertices

    @property
    def verts_per_particle(self) -> int:
        return int(self.faces.max()) + 1

    def name(self, index: int) -> str:
        return f'particles_{self.kind}_{index}'


#: Capacities: rain and dust fit their whole field at intensity 1 (weather_model.MAX_COUNT:
#: 800 drops over 4 bins of ~200, 300 grains); snow shows ~240 of its 800 flakes per camera,
#: beyond 512 the farthest are dropped as geoms were beyond the scene's capacity.
LAYOUTS = {'rain': SkinLayout('rain', RAIN_ALPHA_BINS, 256, QUAD_FACES),
           'dust': SkinLayout('dust', 1, 320, QUAD_FACES),
           'snow': SkinLayout('snow', 1, 512, ICOSA_FACES)}


def add_particle_skins(spec: mujoco.MjSpec) -> None:
    """Add every particle skin (all vertices at the origin, bound to the world body)."""
    for layout in LAYOUTS.values():
        per = layout.verts_per_particle
        nvert = layout.capacity * per
        faces = (layout.faces[None, :, :]
                 + per * np.arange(layout.capacity, dtype=np.int32)[:, None, None])
        for index in range(layout.bins):
            skin = spec.add_skin()
            skin.name = layout.name(index)
            skin.group = SKIN_GROUP
            skin.vert = [0.0] * (3 * nvert)
            skin.face = faces.reshape(-1).tolist()
            skin.bodyname = ['world']
            skin.bindpos = [0.0, 0.0, 0.0]
            skin.bindquat = [1.0, 0.0, 0.0, 0.0]
            skin.vertid = [list(range(nvert))]
            skin.vertweight = [[1.0] * nvert]


@dataclass(frozen=True)
class SkinStyle:
    """What the skin geoms of one species are drawn with (a skin has one colour)."""

    rgba: np.ndarray  # (skins, 4) float32: one colour per skin
    emission: float
    specular: float
    shininess: float


class ParticleSkins:
    """The particle skins of a compiled model and where their vertices live in a scene.

    Args:
        model: a model with the skins of :func:`add_particle_skins`.

    Raises:
        KeyError: the model lacks one of them (use :meth:`of` to ask first).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.ids: dict[tuple[str, int], int] = {}
        for layout in LAYOUTS.values():
            for index in range(layout.bins):
                skin_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SKIN, layout.name(index))
                if skin_id < 0:
                    raise KeyError(layout.name(index))
                self.ids[(layout.kind, index)] = skin_id
        self._vertadr = np.array(model.skin_vertadr)

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ParticleSkins | None:
        """The model's particle skins, or None for a model built without them."""
        try:
            return cls(model)
        except KeyError:
            return None

    def clear(self, scene: mujoco.MjvScene) -> None:
        """Draw and upload nothing of the particle skins until :meth:`write` fills one."""
        ids = list(self.ids.values())
        scene.skinvertnum[ids] = 0
        scene.skinfacenum[ids] = 0

    def write(self, scene: mujoco.MjvScene, kind: str, index: int, vertices: np.ndarray,
              normals: np.ndarray) -> int:
        """Put ``vertices``/``normals`` (n, verts per particle, 3) in the scene's skin.

        Sets the skin's vertex and face counts in the scene to what was written, so
        ``mjr_render`` uploads and draws only those.  Returns the skin id.
        """
        layout = LAYOUTS[kind]
        skin_id = self.ids[(kind, index)]
        n = vertices.shape[0]
        if n > layout.capacity:
            raise ValueError(f'{n} particles for skin {layout.name(index)} of '
                             f'{layout.capacity}')
        count = n * layout.verts_per_particle
        start = 3 * int(self._vertadr[skin_id])
        scene.skinvert[start:start + 3 * count] = vertices.reshape(-1)
        scene.skinnormal[start:start + 3 * count] = normals.reshape(-1)
        scene.skinvertnum[skin_id] = count
        scene.skinfacenum[skin_id] = n * layout.faces.shape[0]
        return skin_id


#: Corner signs of a streak's quad along its axis and across it (0-1-2-3 around the rectangle).
_ALONG_SIGN = np.array([-1.0, 1.0, 1.0, -1.0])[:, None]
_ACROSS_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])[:, None]


def streak_quads(centre: np.ndarray, axis: np.ndarray, half_length: np.ndarray,
                 half_width: np.ndarray, cam_pos: np.ndarray) -> np.ndarray:
    """Camera-facing rectangles along ``axis`` (n, 4, 3), wound front-facing for that camera.

    ``centre`` (n, 3); ``axis`` (3,) unit, the species' streak direction (its velocity);
    ``half_length``/``half_width`` (n,) metres.  Written for few numpy calls: on a few
    hundred rows each costs microseconds whatever it does (``np.cross`` ~100 us).
    """
    ax, ay, az = (float(v) for v in axis)
    # side = axis x view, as view @ skew(axis).T
    skew_t = np.array([[0.0, az, -ay], [-az, 0.0, ax], [ay, -ax, 0.0]])
    side = (centre - cam_pos) @ skew_t
    side *= (half_width / np.maximum(np.linalg.norm(side, axis=1), 1e-12))[:, None]
    along = half_length[:, None] * np.asarray(axis, float)
    # along x side ~ axis x (axis x view) = -view (perpendicular part): it points at the
    # camera, so 0-1-2 is counter-clockwise on screen.
    return (centre[:, None, :] + _ALONG_SIGN * along[:, None, :]
            + _ACROSS_SIGN * side[:, None, :])


def flakes(centre: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedra (n, 12, 3) of the spheres' mean projected area, and their radial normals."""
    unit = ICOSA_UNIT[None, :, :]
    vertices = centre[:, None, :] + unit * (ICOSA_RADIUS * radius)[:, None, None]
    return vertices, np.broadcast_to(unit, vertices.shape)


#: Light types ``mjr_render`` draws (point and image lights are ignored by it).
_DRAWN_LIGHTS = (int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
                 int(mujoco.mjtLightType.mjLIGHT_SPOT))


def unlit_style(colours: np.ndarray,
                scene: mujoco.MjvScene) -> tuple[SkinStyle, np.ndarray]:
    """The style and the normal that make lit skins show ``colours`` as unlit lines would.

    ``colours`` (skins, 4) RGBA.  Fixed-function lighting gives ``emission*c + c*ambient +
    c*diffuse*max(0, n.l) + spec``: with the normal facing away from every light that
    diffuses or reflects, emission 1 and no specular, a colour ``c = rgba / (1 + ambient)``
    is lit back to ``rgba`` (per channel).
    """
    ambient = np.zeros(3)
    away = np.zeros(3)
    for i in range(scene.nlight):
        light = scene.lights[i]
        if int(light.type) not in _DRAWN_LIGHTS:
            continue
        ambient += light.ambient
        if np.any(light.diffuse > 0) or np.any(light.specular > 0):
            away += light.dir / max(float(np.linalg.norm(light.dir)), 1e-12)
    norm = np.linalg.norm(away)
    normal = away / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])
    lit = np.array(colours, np.float32)
    lit[:, :3] = (np.asarray(colours, float)[:, :3] / (1.0 + ambient)).astype(np.float32)
    return SkinStyle(lit, 1.0, 0.0, 0.0), normal
