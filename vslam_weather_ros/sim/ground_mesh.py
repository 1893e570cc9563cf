"""Ground meshes whose texture never repeats at one period: per-region texture transforms.

A periodic ground texture is a place-recognition trap: ORB-SLAM3 closed false loops at exact
multiples of the terrain texture's 22.5 m period (issue 9).  Here the ground is split into
irregular *regions* (cells of the height grid grouped by the nearest of seeded, jittered seed
points ~``spacing_m`` apart); each region shows one of several texture *variants* under its own
random rotation (any angle) and offset.  Region borders follow the grid's cells, so they are
jagged lines at the sample spacing, not a straight grid.  Neighbouring regions share vertex
positions and normals (no cracks, continuous shading); only their texture coordinates differ,
so each region gets its own copy of its vertices.

One mesh is emitted per (tile, LOD level, variant): a variant's texture is one material, and
a tile is the unit of frustum culling and level-of-detail switching.  Texture coordinates run
``1 / period_m`` per metre and wrap (MuJoCo repeats 2-D textures), so any offset is seamless
inside a region.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class Regions:
    """Jittered seed points on a square lattice, each with a texture variant and transform.

    Attributes:
        origin: lattice origin (x, y) in metres.
        spacing_m: lattice step; regions are about this wide.
        points: (ny, nx, 2) seed positions.
        variant: (ny, nx) texture variant index.
        angle: (ny, nx) texture rotation (rad).
        offset: (ny, nx, 2) texture offset (in texture periods).
    """

    origin: np.ndarray
    spacing_m: float
    points: np.ndarray
    variant: np.ndarray
    angle: np.ndarray
    offset: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator, lo: tuple[float, float], hi: tuple[float, float],
             spacing_m: float, variants: int) -> Regions:
        """Seed regions over the rectangle ``lo``..``hi`` (one lattice cell of margin)."""
        origin = np.asarray(lo, float) - spacing_m
        nx = int(math.ceil((hi[0] - origin[0]) / spacing_m)) + 2
        ny = int(math.ceil((hi[1] - origin[1]) / spacing_m)) + 2
        gy, gx = np.mgrid[0:ny, 0:nx].astype(float)
        jitter = rng.uniform(0.0, 1.0, (ny, nx, 2))
        points = origin + (np.stack([gx, gy], -1) + jitter) * spacing_m
        variant = rng.integers(0, variants, (ny, nx))
        angle = rng.uniform(0.0, 2.0 * math.pi, (ny, nx))
        offset = rng.uniform(0.0, 1.0, (ny, nx, 2))
        return cls(origin, float(spacing_m), points, variant, angle, offset)

    def nearest(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat index (into the lattice) of the nearest seed point to each (x, y)."""
        ny, nx = self.variant.shape
        ix = np.clip(np.floor((x - self.origin[0]) / self.spacing_m).astype(int), 1, nx - 2)
        iy = np.clip(np.floor((y - self.origin[1]) / self.spacing_m).astype(int), 1, ny - 2)
        best = np.full(np.shape(x), np.inf)
        out = np.zeros(np.shape(x), int)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                jy, jx = iy + dy, ix + dx
                p = self.points[jy, jx]
                d = (p[..., 0] - x) ** 2 + (p[..., 1] - y) ** 2
                closer = d < best
                best = np.where(closer, d, best)
                out = np.where(closer, jy * nx + jx, out)
        return out

    def uv(self, region: np.ndarray, x: np.ndarray, y: np.ndarray,
           period_m: float) -> np.ndarray:
        """Texture coordinates (N, 2) of world points (x, y) under their region's transform."""
        a = self.angle.ravel()[region]
        o = self.offset.reshape(-1, 2)[region]
        c, s = np.cos(a), np.sin(a)
        u = (c * x - s * y) / period_m + o[:, 0]
        v = (s * x + c * y) / period_m + o[:, 1]
        return np.stack([u, v], 1)


@dataclass
class MeshPart:
    """Triangles of one variant of one tile: float64 vertices (N, 3), normals, uv, faces."""

    variant: int
    verts: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray


def grid_normals(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Unit normals (ny, nx, 3) of a height grid z[row=y, col=x] (central differences)."""
    dzdx = np.gradient(z, xs, axis=1)
    dzdy = np.gradient(z, ys, axis=0)
    n = np.stack([-dzdx, -dzdy, np.ones_like(z)], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def tile_parts(xs: np.ndarray, ys: np.ndarray, z: np.ndarray, normals: np.ndarray,
               regions: Regions | None, period_m: float, *, skirt_m: float = 0.0,
               single: bool = False) -> list[MeshPart]:
    """Triangulate one tile of a height grid, split by region variant.

    Args:
        xs, ys: sample coordinates (nx,), (ny,) of this tile (metres).
        z: heights (ny, nx); normals: (ny, nx, 3).
        regions: texture regions, or None for one plain metric mapping (variant 0).
        period_m: metres per texture repeat.
        skirt_m: when > 0, a vertical strip this deep hangs from the tile's border, so a gap
            to a lower, coarser neighbour never shows the sky through the ground.
        single: the whole tile takes the transform of the region at its centre (one mesh:
            for far levels of detail, where a draw call costs more than variety is worth).
    """
    ny, nx = z.shape
    gx, gy = np.meshgrid(xs, ys)
    cx = (gx[:-1, :-1] + gx[1:, 1:]) / 2.0
    cy = (gy[:-1, :-1] + gy[1:, 1:]) / 2.0
    if regions is None:
        cell_region = np.zeros(cx.shape, int)
        variant_of = np.zeros(1, int)
    elif single:
        mid = regions.nearest(np.array([(xs[0] + xs[-1]) / 2]), np.array([(ys[0] + ys[-1]) / 2]))
        cell_region = np.full(cx.shape, int(mid[0]))
        variant_of = regions.variant.ravel()
    else:
        cell_region = regions.nearest(cx, cy)
        variant_of = regions.variant.ravel()
    parts: dict[int, list] = {}
    for region in np.unique(cell_region):
        cells = cell_region == region
        corner = np.zeros((ny, nx), bool)
        corner[:-1, :-1] |= cells
        corner[1:, :-1] |= cells
        corner[:-1, 1:] |= cells
        corner[1:, 1:] |= cells
        index = np.full((ny, nx), -1, int)
        index[corner] = np.arange(int(corner.sum()))
        px, py = gx[corner], gy[corner]
        verts = np.stack([px, py, z[corner]], 1)
        if regions is None:
            uvs = np.stack([px / period_m, py / period_m], 1)
        else:
            uvs = regions.uv(np.full(px.shape, region), px, py, period_m)
        r, c = np.nonzero(cells)
        a, b = index[r, c], index[r, c + 1]
        d, e = index[r + 1, c], index[r + 1, c + 1]
        faces = np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, d], 1)])
        parts.setdefault(int(variant_of[region]), []).append(
            (verts, normals[corner], uvs, faces))
    out = []
    for variant in sorted(parts):
        offset = 0
        vs, ns, ts, fs = [], [], [], []
        for verts, norms, uvs, faces in parts[variant]:
            vs.append(verts)
            ns.append(norms)
            ts.append(uvs)
            fs.append(faces + offset)
            offset += len(verts)
        out.append(MeshPart(variant, np.concatenate(vs), np.concatenate(ns),
                            np.concatenate(ts), np.concatenate(fs)))
    if skirt_m > 0.0 and out:
        out[0] = _with_skirt(out[0], xs, ys, z, period_m, skirt_m)
    return out


def _with_skirt(part: MeshPart, xs: np.ndarray, ys: np.ndarray, z: np.ndarray,
                period_m: float, depth_m: float) -> MeshPart:
    """Append a downward strip along the tile border to ``part`` (both windings)."""
    ny, nx = z.shape
    border = ([(0, j) for j in range(nx)] + [(i, nx - 1) for i in range(1, ny)] +
              [(ny - 1, j) for j in range(nx - 2, -1, -1)] +
              [(i, 0) for i in range(ny - 2, 0, -1)] + [(0, 0)])
    rows = np.array([b[0] for b in border])
    cols = np.array([b[1] for b in border])
    top = np.stack([xs[cols], ys[rows], z[rows, cols]], 1)
    bottom = top - [0.0, 0.0, depth_m]
    n = len(top)
    verts = np.concatenate([top, bottom])
    normals = np.tile([0.0, 0.0, 1.0], (2 * n, 1))
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(top, axis=0), axis=1))])
    uvs = np.concatenate([np.stack([along / period_m, np.zeros(n)], 1),
                          np.stack([along / period_m, np.full(n, depth_m / period_m)], 1)])
    i = np.arange(n - 1)
    quads = np.concatenate([np.stack([i, i + 1, n + i + 1], 1),
                            np.stack([i, n + i + 1, n + i], 1)])
    faces = np.concatenate([quads, quads[:, ::-1]]) + len(part.verts)
    return MeshPart(part.variant, np.concatenate([part.verts, verts]),
                    np.concatenate([part.normals, normals]), np.concatenate([part.uvs, uvs]),
                    np.concatenate([part.faces, faces]))
