"""Numpy frustum and size culling of an ``mjvScene`` after ``mjv_updateScene``.

MuJoCo draws every geom the scene holds; on a CPU rasteriser the cost is dominated by the draw
call per geom, not by its triangles (see MUJOCO_FACTS).  The suburb has over a thousand geoms
but a camera sees a fraction of them, and many of those are a few pixels wide.  Dropping geoms
whose bounding sphere lies outside the view frustum or projects under ``min_px`` pixels halves
the frame time without changing a pixel that matters.

The scene's ``geoms`` array is a C array of 256-byte ``mjvGeom`` structs; a numpy structured
view over it (offsets from ``mjvisualize.h``) reads positions and bounds of thousands of geoms
in microseconds and compacts the kept ones in place.
"""

from __future__ import annotations

import ctypes

import mujoco
import numpy as np

#: Offsets of the fields we read in ``struct mjvGeom`` (MuJoCo 3.x/4.x layout, 256 bytes).
_GEOM_DTYPE = np.dtype({
    'names': ['type', 'objtype', 'objid', 'size', 'pos', 'modelrbound'],
    'formats': ['<i4', '<i4', '<i4', ('<f4', 3), ('<f4', 3), '<f4'],
    'offsets': [0, 8, 12, 40, 52, 248],
    'itemsize': 256,
})


def scene_geom_view(scene: mujoco.MjvScene) -> tuple[np.ndarray, np.ndarray]:
    """(structured view, raw uint8 (maxgeom, 256) view) over ``scene.geoms``.

    The views alias MuJoCo's memory and stay valid as long as ``scene`` lives.
    """
    first = scene.geoms[0]
    size_addr = first.size.__array_interface__['data'][0]
    base = size_addr - 40
    stride = scene.geoms[1].size.__array_interface__['data'][0] - size_addr
    if stride != _GEOM_DTYPE.itemsize:
        raise RuntimeError(f'unexpected mjvGeom size {stride}; culling layout needs update')
    buf = (ctypes.c_uint8 * (stride * scene.maxgeom)).from_address(base)
    raw = np.ctypeslib.as_array(buf).reshape(scene.maxgeom, stride)
    return raw.view(_GEOM_DTYPE).reshape(scene.maxgeom), raw


#: Level-of-detail convention: a model geom named ``<x>__lod<k>`` is drawn only while its
#: distance to the camera lies in ``[switch[k-1], switch[k])``, with ``switch`` the data of
#: the model numeric ``lod_switch_m`` (ascending metres; switch[-1] = 0, switch[n] = inf).
LOD_SUFFIX = '__lod'
LOD_SWITCH_NUMERIC = 'lod_switch_m'


#: Geom group of the ground (terrain tiles, lawn): drawn after everything else in view, as
#: the unbounded plane was, so the early depth test skips the ground hidden under roads,
#: houses and rocks.  Renderers show groups 0-2 by default, so it stays visible everywhere.
GROUND_GROUP = 1


def lod_name(base: str, level: int) -> str:
    return f'{base}{LOD_SUFFIX}{level}'


def lod_ranges(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray] | None:
    """Per model geom (min, max) camera distance for drawing, from the LOD naming convention.

    Returns None when the model has no ``lod_switch_m`` numeric (nothing is switched).
    """
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, LOD_SWITCH_NUMERIC)
    if nid < 0:
        return None
    adr, size = model.numeric_adr[nid], model.numeric_size[nid]
    edges = np.concatenate([[0.0], model.numeric_data[adr:adr + size], [np.inf]])
    lo = np.zeros(model.ngeom, np.float32)
    hi = np.full(model.ngeom, np.inf, np.float32)
    for i in range(model.ngeom):
        name = model.geom(i).name
        head, sep, level = name.rpartition(LOD_SUFFIX)
        if sep and head and level.isdigit() and int(level) < edges.size - 1:
            lo[i], hi[i] = edges[int(level)], edges[int(level) + 1]
    return lo, hi


class FrustumCuller:
    """Drops scene geoms outside a pinhole camera's frustum or smaller than ``min_px``.

    Geoms without a model bounding radius (planes, decor) are always kept.  With ``lod``
    (see :func:`lod_ranges`), model geoms are also switched by camera distance.  With
    ``draw_last`` (bool per model geom, e.g. ``model.geom_group == GROUND_GROUP``) those geoms
    are drawn after all others, each set front to back.
    """

    def __init__(self, scene: mujoco.MjvScene, *, width: int, height: int, fx: float,
                 fy: float, far_m: float, min_px: float = 2.0,
                 lod: tuple[np.ndarray, np.ndarray] | None = None,
                 draw_last: np.ndarray | None = None) -> None:
        self._scene = scene
        self._geoms, self._raw = scene_geom_view(scene)
        self._tan_x = (width / 2.0) / fx
        self._tan_y = (height / 2.0) / fy
        self._sec_x = float(np.sqrt(1.0 + self._tan_x ** 2))
        self._sec_y = float(np.sqrt(1.0 + self._tan_y ** 2))
        self._fy = fy
        self._far = far_m
        self._min_px = min_px
        self._lod = lod
        #: Per model geom: True for ground geoms, ordered after all others (GROUND_GROUP).
        self._draw_last = draw_last
        self.front_to_back = True
        #: False keeps every geom in view (LOD switching and ordering still apply).
        self.frustum = True

    def cull(self, cam_pos: np.ndarray, cam_xmat: np.ndarray) -> int:
        """Compact the scene to the visible geoms; returns how many were dropped.

        Args:
            cam_pos: camera position in the world (3,).
            cam_xmat: camera orientation, 3x3 with columns = camera x, y, z axes in the world
                (MuJoCo cameras look along -z, y up).
        """
        n = self._scene.ngeom
        if n == 0:
            return 0
        g = self._geoms[:n]
        rb = g['modelrbound']
        rel = g['pos'] - cam_pos.astype(np.float32)
        rot = cam_xmat.astype(np.float32)
        # Element-wise products and sums only: BLAS/einsum kernels may round differently with
        # the arrays' memory alignment, and a last-bit flip in a borderline cull or in the
        # draw order changed a depth image between two identical runs.
        pc = (rel[:, 0:1] * rot[0] + rel[:, 1:2] * rot[1]) + rel[:, 2:3] * rot[2]
        depth = -pc[:, 2]
        dist = np.sqrt((pc[:, 0] * pc[:, 0] + pc[:, 1] * pc[:, 1]) + pc[:, 2] * pc[:, 2])
        if not self.frustum:
            visible = np.ones(n, bool)
        else:
            visible = (
                (depth > -rb)
                & (depth - rb < self._far)
                & (np.abs(pc[:, 0]) <= depth * self._tan_x + rb * self._sec_x)
                & (np.abs(pc[:, 1]) <= depth * self._tan_y + rb * self._sec_y)
                & ((rb * self._fy >= self._min_px * dist) | (dist <= rb))
            )
        keep = visible | (rb <= 0.0)
        if self._lod is not None:
            is_model = g['objtype'] == int(mujoco.mjtObj.mjOBJ_GEOM)
            objid = np.where(is_model, g['objid'], 0)
            lo, hi = self._lod[0][objid], self._lod[1][objid]
            keep &= ~is_model | ((dist >= lo) & (dist < hi))
        idx = np.flatnonzero(keep)
        kept = idx.size
        if self.front_to_back:
            # Near geoms first, unbounded ones (ground plane) last: the rasteriser's early
            # depth test then skips shading most of the overdrawn pixels.
            key = np.where(rb[idx] > 0.0, dist[idx] - rb[idx], np.inf)
            if self._draw_last is not None:
                sub = g[idx]
                model = sub['objtype'] == int(mujoco.mjtObj.mjOBJ_GEOM)
                last = model & self._draw_last[np.where(model, sub['objid'], 0)]
                idx = idx[np.lexsort((key, last))]
            else:
                idx = idx[np.argsort(key, kind='stable')]
        self._raw[:kept] = self._raw[idx]
        self._scene.ngeom = kept
        return n - kept
