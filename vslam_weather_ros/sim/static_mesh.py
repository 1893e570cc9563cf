"""Static world geometry merged into a few textured meshes, chunked for culling.

On llvmpipe a frame's cost is dominated by draw calls (~20-30 us per geom, whatever its
triangle count; MUJOCO_FACTS), and the suburb drew 300-500 culled geoms per camera.  The
builders therefore add their boxes, cylinders and ellipsoids here instead of to the spec: each
primitive becomes triangles with explicit normals and texture coordinates, appended to the
batch of its material and of its ground *chunk* (a square of :attr:`StaticBatcher.chunk_m`).
:meth:`StaticBatcher.emit` turns every (material, chunk) batch into one mesh geom.  Chunks keep
frustum culling useful (what is behind the camera is still dropped); small objects (bounding
radius under ``detail_radius_m``) go to separate *detail* chunks named with the LOD convention
of :mod:`vslam_weather_ros.sim.culling`, so they stop being drawn beyond a draw distance, as
the per-geom size culling dropped them before.

MuJoCo meshes carry no per-vertex colour, hence one batch per material; their texture
coordinates are used as given (mesh materials here all have ``texrepeat`` 1), so any repeat
or per-metre scale is baked into the coordinates:

* ``'face'``: each face of a box shows the whole texture ``repeat`` times (facades);
* ``'metric'``: texture coordinates are face-local metres times ``repeat`` (texels per metre,
  concrete, fences: the texture keeps its size whatever the box);
* cylinders and ellipsoids wrap the texture ``repeat[0]`` times around and ``repeat[1]``
  times from bottom to top.

Vertices are float64 until :meth:`emit`, where they are made relative to the chunk centre:
the same inputs give the same model bytes (determinism).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import mujoco
import numpy as np

from vslam_weather_ros.sim.culling import lod_name

#: The six faces of a unit box: (normal axis, sign, u axis, v axis).  v is up on side faces
#: (texture rows then run upright: windows, siding); on top/bottom faces u, v follow x, y.
_BOX_FACES = ((0, 1, 1, 2), (0, -1, 1, 2), (1, 1, 0, 2), (1, -1, 0, 2),
              (2, 1, 0, 1), (2, -1, 0, 1))


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(q) for q in quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass
class _Batch:
    verts: list = field(default_factory=list)
    normals: list = field(default_factory=list)
    uvs: list = field(default_factory=list)
    faces: list = field(default_factory=list)
    count: int = 0
    nvert: int = 0

    def add(self, v: np.ndarray, n: np.ndarray, uv: np.ndarray, f: np.ndarray) -> None:
        self.verts.append(v)
        self.normals.append(n)
        self.uvs.append(uv)
        self.faces.append(f + self.nvert)
        self.nvert += len(v)
        self.count += 1


class StaticBatcher:
    """Collects static primitives per (material, chunk) and emits one mesh geom per batch.

    Args:
        chunk_m: side of the square ground chunks (metres).  Smaller chunks cull better but
            cost more draw calls; 40 m keeps a camera at ~20-50 chunk draws.
        detail_radius_m: primitives with a smaller bounding radius go to detail chunks.
        detail_level: LOD level (see :func:`culling.lod_name`) of the detail chunks: they are
            drawn only while the chunk is within that level's distance band.
        slices, stacks: tessellation of round primitives (MuJoCo's numslices / numstacks).
    """

    def __init__(self, *, chunk_m: float = 40.0, detail_radius_m: float = 1.0,
                 detail_level: int = 0, slices: int = 12, stacks: int = 8) -> None:
        self.chunk_m = float(chunk_m)
        self.detail_radius_m = float(detail_radius_m)
        self.detail_level = int(detail_level)
        self._batches: dict[tuple[str, int, int, bool], _Batch] = {}
        #: Centres of the primitives added, per material (what the world contains, however
        #: it is drawn).
        self.placed: dict[str, list[np.ndarray]] = {}
        self._aliases: dict[str, tuple[str, np.ndarray]] = {}
        self._unit_cyl = _unit_cylinder(slices)
        self._unit_sphere = _unit_sphere(slices, stacks)

    # Primitives ------------------------------------------------------------------------------
    def box(self, material: str, half: np.ndarray, pos: np.ndarray, quat=None, *,
            uv: str = 'face', repeat=(1.0, 1.0), offset=(0.0, 0.0)) -> None:
        """Add a box of half sizes ``half`` at ``pos`` rotated by ``quat`` (w, x, y, z).

        ``offset`` shifts the texture coordinates (in texture repeats) on every face.
        """
        half = np.asarray(half, float)
        verts, normals, uvs, faces = [], [], [], []
        rep = np.asarray(repeat, float)
        for axis, sign, ua, va in _BOX_FACES:
            corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
            p = np.zeros((4, 3))
            p[:, axis] = sign * half[axis]
            # Keep the winding counter-clockwise seen from outside.
            cu = corners[:, 0] * (sign if axis != 1 else -sign)
            p[:, ua] = cu * half[ua]
            p[:, va] = corners[:, 1] * half[va]
            if uv == 'metric':
                t = np.stack([(cu + 1) * half[ua], (corners[:, 1] + 1) * half[va]], 1) * rep
            else:
                t = np.stack([(cu + 1) / 2, (corners[:, 1] + 1) / 2], 1) * rep
            n = np.zeros((4, 3))
            n[:, axis] = sign
            base = len(verts) * 4
            verts.append(p)
            normals.append(n)
            uvs.append(t)
            faces.append(np.array([[0, 1, 2], [0, 2, 3]]) + base)
        v = np.concatenate(verts)
        f = np.concatenate(faces)
        # Outward-facing triangles: flip those whose winding points inwards.
        vn = np.concatenate(normals)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        inward = (cross * vn[f[:, 0]]).sum(1) < 0
        f[inward] = f[inward][:, ::-1]
        self._add(material, v, vn, np.concatenate(uvs) + np.asarray(offset, float), f, pos,
                  quat, float(np.linalg.norm(half)))

    def cylinder(self, material: str, radius: float, half_height: float, pos: np.ndarray,
                 quat=None, *, repeat=(1.0, 1.0)) -> None:
        """Add a capped cylinder along its local z."""
        v, n, t, f = self._unit_cyl
        scale = np.array([radius, radius, half_height])
        self._add(material, v * scale, n, t * np.asarray(repeat, float), f, pos, quat,
                  math.hypot(radius, half_height))

    def ellipsoid(self, material: str, radii: np.ndarray, pos: np.ndarray, quat=None, *,
                  repeat=(1.0, 1.0)) -> None:
        """Add an ellipsoid with semi-axes ``radii`` (smooth normals)."""
        radii = np.asarray(radii, float)
        v, n, t, f = self._unit_sphere
        normals = n / radii
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        self._add(material, v * radii, normals, t * np.asarray(repeat, float), f, pos, quat,
                  float(radii.max()))

    def triangles(self, material: str, verts: np.ndarray, normals: np.ndarray,
                  uvs: np.ndarray, faces: np.ndarray) -> None:
        """Add ready-made world-frame triangles as one primitive: road strips, decals."""
        verts = np.asarray(verts, float)
        centre = (verts.min(0) + verts.max(0)) / 2.0
        radius = float(np.linalg.norm(verts - centre, axis=1).max())
        self._add(material, verts - centre, np.asarray(normals, float), np.asarray(uvs, float),
                  np.asarray(faces, int), centre, None, radius)

    def alias(self, material: str, atlas_material: str, rect: tuple) -> None:
        """Draw ``material``'s primitives with ``atlas_material``, texture in ``rect``.

        ``rect`` (u0, v0, u1, v1) is where the material's image lies in the atlas; the
        primitive's own 0..1 texture coordinates are mapped into it.  Primitives are still
        counted under ``material`` in :attr:`placed`.
        """
        self._aliases[material] = (atlas_material, np.asarray(rect, float))

    def _add(self, material: str, v: np.ndarray, n: np.ndarray, uv: np.ndarray, f: np.ndarray,
             pos, quat, radius: float) -> None:
        self.placed.setdefault(material, []).append(np.asarray(pos, float))
        if material in self._aliases:
            material, rect = self._aliases[material]
            uv = rect[:2] + uv * (rect[2:] - rect[:2])
        pos = np.asarray(pos, float)
        if quat is not None:
            rot = quat_to_matrix(quat)
            v = v @ rot.T
            n = n @ rot.T
        v = v + pos
        detail = radius < self.detail_radius_m
        key = (material, int(math.floor(pos[0] / self.chunk_m)),
               int(math.floor(pos[1] / self.chunk_m)), detail)
        self._batches.setdefault(key, _Batch()).add(v, n, uv, f)

    # Output ----------------------------------------------------------------------------------
    def emit(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, prefix: str = 'static') -> int:
        """Add one mesh asset and geom per batch (sorted keys: deterministic); returns count."""
        for key in sorted(self._batches):
            material, ix, iy, detail = key
            batch = self._batches[key]
            base = f'{prefix}_{material}_{ix}_{iy}'
            name = lod_name(base + '_detail', self.detail_level) if detail else base
            add_mesh_geom(spec, body, name, material, np.concatenate(batch.verts),
                          np.concatenate(batch.normals), np.concatenate(batch.uvs),
                          np.concatenate(batch.faces))
        emitted = len(self._batches)
        self._batches.clear()
        return emitted


def add_mesh_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, material: str,
                  verts: np.ndarray, normals: np.ndarray, uvs: np.ndarray,
                  faces: np.ndarray, group: int = 0) -> mujoco.MjsGeom:
    """Add a visual-only mesh asset + geom (vertices stored relative to their box centre).

    Float32 vertices near the origin keep millimetres at 300 m; the geom sits at the centre.
    """
    centre = (verts.min(0) + verts.max(0)) / 2.0
    mesh = spec.add_mesh(name=name)
    mesh.uservert = (verts - centre).astype(np.float32).ravel().tolist()
    mesh.usernormal = normals.astype(np.float32).ravel().tolist()
    mesh.usertexcoord = uvs.astype(np.float32).ravel().tolist()
    mesh.userface = faces.astype(np.int32).ravel().tolist()
    # Shell inertia accepts open surfaces (ground tiles, skirts); the geoms are static anyway.
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, pos=centre.tolist(),
                      material=material, name=name)
    g.contype = 0
    g.conaffinity = 0
    g.group = group
    return g


def _unit_cylinder(slices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Make a unit-radius cylinder, z in [-1, 1]: side (seam column duplicated) and two caps."""
    a = np.linspace(0.0, 2.0 * math.pi, slices + 1)
    c, s = np.cos(a), np.sin(a)
    side_v = np.concatenate([np.stack([c, s, -np.ones_like(a)], 1),
                             np.stack([c, s, np.ones_like(a)], 1)])
    side_n = np.concatenate([np.stack([c, s, np.zeros_like(a)], 1)] * 2)
    u = a / (2.0 * math.pi)
    side_t = np.concatenate([np.stack([u, np.zeros_like(u)], 1),
                             np.stack([u, np.ones_like(u)], 1)])
    k = slices + 1
    side_f = [[i, i + 1, k + i + 1] for i in range(slices)] + \
             [[i, k + i + 1, k + i] for i in range(slices)]
    verts, normals, uvs, faces = [side_v], [side_n], [side_t], [np.array(side_f)]
    offset = 2 * k
    for z in (-1.0, 1.0):
        ring = np.stack([c[:-1], s[:-1], np.full(slices, z)], 1)
        cap_v = np.concatenate([[[0.0, 0.0, z]], ring])
        cap_n = np.tile([0.0, 0.0, z], (slices + 1, 1))
        cap_t = (cap_v[:, :2] + 1.0) / 2.0
        tri = [[0, 1 + i, 1 + (i + 1) % slices] for i in range(slices)]
        tri = np.array(tri) if z > 0 else np.array(tri)[:, ::-1]
        verts.append(cap_v)
        normals.append(cap_n)
        uvs.append(cap_t)
        faces.append(tri + offset)
        offset += slices + 1
    return (np.concatenate(verts), np.concatenate(normals), np.concatenate(uvs),
            np.concatenate(faces))


def _unit_sphere(slices: int, stacks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    np.ndarray]:
    """Make a unit UV sphere (seam column duplicated so texture coordinates wrap cleanly)."""
    a = np.linspace(0.0, 2.0 * math.pi, slices + 1)
    b = np.linspace(-math.pi / 2, math.pi / 2, stacks + 1)
    aa, bb = np.meshgrid(a, b)
    v = np.stack([np.cos(bb) * np.cos(aa), np.cos(bb) * np.sin(aa), np.sin(bb)], -1).reshape(-1, 3)
    t = np.stack([aa / (2 * math.pi), (bb + math.pi / 2) / math.pi], -1).reshape(-1, 2)
    k = slices + 1
    faces = []
    for j in range(stacks):
        for i in range(slices):
            p = j * k + i
            if j > 0:
                faces.append([p, p + 1, p + k + 1])
            if j < stacks - 1:
                faces.append([p, p + k + 1, p + k])
    return v, v.copy(), t, np.array(faces)
