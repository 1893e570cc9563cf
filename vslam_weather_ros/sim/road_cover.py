"""Road wetness, snow and leaves: the road texture blended with seeded cover masks.

The paper's road-cover levels are fractions of the road surface, so the mask is built to cover
*exactly* that fraction: smooth periodic noise (seamless when the texture repeats along a leg) is
ranked and the top ``round(level * N)`` texels are covered, which is thresholding at the noise's
``1 - level`` quantile without the ties.  Each layer has its own noise, drawn in a fixed order
from the world's material generator, so the same seed gives the same road.

Looks, layered bottom to top: wet asphalt is darker with a faint cool sky sheen (markings stay
visible, dimmer); leaves are a carpet of single leaves (:func:`leaf_carpet`); snow is bright,
slightly blue-white with fine grain and hides the markings.  A MuJoCo material is per geom, so
specularity follows the *mean* cover (wet road shinier).  Mirror reflections are not used:
MuJoCo draws the whole scene once more per reflective geom, which would double the frame cost.
"""

from __future__ import annotations

import numpy as np

from vslam_weather_ros.errors import WeatherError
from vslam_weather_ros.sim import textures as tx
from vslam_weather_ros.sim.weather_model import LEAF_COLOURS, RoadCover

WET_DARKENING = 0.52
WET_SHEEN_RGB = (0.015, 0.018, 0.022)
SNOW_RGB = (0.90, 0.92, 0.96)


def cover_mask(noise: np.ndarray, fraction: float) -> np.ndarray:
    """Boolean mask of the ``round(fraction * N)`` highest noise texels: exact coverage."""
    if not 0.0 <= fraction <= 1.0:
        raise WeatherError(f'road cover fraction {fraction!r} is outside [0, 1]')
    flat = noise.ravel()
    k = int(round(fraction * flat.size))
    mask = np.zeros(flat.size, bool)
    if k > 0:
        mask[np.argpartition(flat, flat.size - k)[flat.size - k:]] = True
    return mask.reshape(noise.shape)


def _noise(rng: np.random.Generator, shape: tuple[int, int], beta: float) -> np.ndarray:
    """Periodic noise of ``shape`` (square textures only: the road texture is square)."""
    if shape[0] != shape[1]:
        raise WeatherError(f'road texture must be square, got {shape[1]}x{shape[0]}')
    return tx.fbm(rng, shape[0], beta=beta)


#: Compacted snow in the wheel paths (lane centres +-2.5 m, wheels +-0.8 m): brightness of
#: the snow there, its half width, and fresh-snow breaks (0.2-1.2 m each) per 2 m of track,
#: on average; slush spots.  Why: a fully
#: covered road was one flat white surface, ORB-SLAM3 found 9 % of its keypoints below the
#: horizon and drifted to 4.1-4.7 m on urban_snow_100 (3 runs, 900 frames; 18x clear air,
#: paper 1.25x).  Real snowy roads show tyre tracks and slush.
#: The tracks' edges are ragged by up to TRACK_RAGGED_M (compacted snow crumbles at the
#: sides), breaks come every few metres, and grit (sand against ice: GRIT_PER_M2 flecks of
#: 3-7 cm) lies on the snow.  Why: with straight, smooth-edged tracks ORB-SLAM3 was still
#: 4.3x worse than clear air on urban_snow_100 (2026-12-18, 3 runs: 1.24 / 1.56 / 1.23 m),
#: while 75 % snow (asphalt showing between drifts) was 0.55x: the only road keypoints sat on
#: straight edges running along the direction of travel, which slide along themselves from
#: frame to frame and pin no position along the road.  Breaks, ragged edges and grit are
#: corners: with them 0.21 / 0.26 / 0.19 m on the same frames (0.72x clear air).
TRACK_OFFSETS_M = (-3.3, -1.7, 1.7, 3.3)
TRACK_SHADE = (0.70, 0.88)
TRACK_HALF_WIDTH_M = (0.11, 0.17)
TRACK_RAGGED_M = 0.05
TRACK_BREAKS = 0.35
SLUSH_SHADE = (0.68, 0.85)
GRIT_SHADE = (0.55, 0.80)
GRIT_PER_M2 = 2.0


def snow_shade(rng: np.random.Generator, size: int, cells: int, *, width_m: float,
               length_m: float, segment_m: float) -> np.ndarray:
    """Brightness multiplier (<= 1) of snow on a road atlas: wheel tracks and slush spots.

    The atlas is ``cells x cells`` strips, columns across the road (``width_m``), rows along
    it (``length_m``), cut by the road mesh at every ``segment_m`` and reversed or mirrored
    there; each strip gets its own tracks (:func:`wheel_tracks`) and spots.
    """
    cell = size // cells
    u = (np.arange(cell) + 0.5) / cell * width_m - width_m / 2.0
    v = (np.arange(cell) + 0.5) / cell * length_m
    yy, xx = np.ogrid[:cell, :cell]
    px_u, px_v = cell / width_m, cell / length_m
    shade = np.ones((size, size), np.float32)
    for r in range(cells):
        for c in range(cells):
            strip = wheel_tracks(rng, u, v, segment_m)
            for _ in range(int(rng.integers(4, 12))):
                cy = rng.uniform(0, cell)
                cx = (rng.choice(TRACK_OFFSETS_M) + rng.normal(0.0, 0.6) + width_m / 2.0) * px_u
                radius = rng.uniform(0.1, 0.3)
                spot = ((yy - cy) / (radius * px_v)) ** 2 + ((xx - cx) / (radius * px_u)) ** 2 < 1
                strip[spot] = np.minimum(strip[spot], rng.uniform(*SLUSH_SHADE))
            _scatter_grit(rng, strip, GRIT_PER_M2 * width_m * length_m, px_u, px_v)
            shade[r * cell:(r + 1) * cell, c * cell:(c + 1) * cell] = strip
    return shade


def _scatter_grit(rng: np.random.Generator, strip: np.ndarray, count: float, px_u: float,
                  px_v: float) -> None:
    """Darken ``count`` (Poisson mean) grit flecks of 3-7 cm into ``strip`` in place."""
    rows, cols = strip.shape
    for _ in range(rng.poisson(count)):
        radius = rng.uniform(0.015, 0.035)
        ry, rx = max(radius * px_v, 0.7), max(radius * px_u, 0.7)
        cy, cx = rng.uniform(0, rows), rng.uniform(0, cols)
        y0, y1 = max(int(cy - ry), 0), min(int(cy + ry) + 2, rows)
        x0, x1 = max(int(cx - rx), 0), min(int(cx + rx) + 2, cols)
        yy, xx = np.ogrid[y0:y1, x0:x1]
        fleck = ((yy + 0.5 - cy) / ry) ** 2 + ((xx + 0.5 - cx) / rx) ** 2 < 1
        block = strip[y0:y1, x0:x1]
        block[fleck] = np.minimum(block[fleck], rng.uniform(*GRIT_SHADE))


def wheel_tracks(rng: np.random.Generator, u: np.ndarray, v: np.ndarray,
                 segment_m: float) -> np.ndarray:
    """Shade (rows ``v`` along, columns ``u`` across, metres) of the four compacted tracks.

    Each track sits at a lane offset symmetric across the road and wanders only between the
    mesh cuts (a sum of sines that vanish at every multiple of ``segment_m``), so any two
    pieces join without a step; so does the raggedness of its two edges.  Its compaction
    varies along it, with fresh-snow breaks.
    """
    strip = np.ones((v.size, u.size), np.float32)
    at_cut = np.abs(np.sin(np.pi * v / segment_m))  # 0 at every cut
    for offset in TRACK_OFFSETS_M:
        wander = sum(rng.uniform(-0.06, 0.06) * np.sin(np.pi * k * v / segment_m)
                     for k in (1, 2, 3))
        half = rng.uniform(*TRACK_HALF_WIDTH_M)
        ragged = [TRACK_RAGGED_M * at_cut * _rough(rng, v, 0.08) for _ in range(2)]
        along = rng.uniform(*TRACK_SHADE) + 0.05 * np.sin(
            2 * np.pi * v / rng.uniform(2.0, 7.0) + rng.uniform(0, 2 * np.pi))
        fresh = np.zeros(v.size, bool)
        for _ in range(rng.poisson(TRACK_BREAKS * float(v.max()) / 2.0)):
            start = rng.uniform(0.0, float(v.max()))
            fresh |= (v >= start) & (v < start + rng.uniform(0.2, 1.2))
        across = u[None, :] - offset - wander[:, None]
        inside = (across > -half - ragged[0][:, None]) & (across < half + ragged[1][:, None])
        track = np.where(fresh, 1.0, np.minimum(along, 1.0))[:, None]
        strip = np.where(inside, np.minimum(strip, track), strip)
    return strip


def _rough(rng: np.random.Generator, v: np.ndarray, scale_m: float) -> np.ndarray:
    """Noise in [-1, 1] along ``v`` (metres) with features about ``scale_m`` long."""
    knots = np.arange(0.0, float(v.max()) + 2 * scale_m, scale_m)
    return np.interp(v, knots, rng.uniform(-1.0, 1.0, knots.size))


#: A leaf on the road: half length and half width (metres), and the mean spacing of their
#: centres (a jittered grid).  Why leaf-sized shapes: the carpet was per-texel palette noise
#: (2 x 4 cm texels, a pixel or two at 5 m), and ORB-SLAM3 on the first 1200 frames of
#: urban_leaves_100 scored 0.59 m against 0.36 m in clear weather (the carpet alone 1.4x,
#: 2026-12-22), where the paper's leaves *helped* (0.51x): corners of texel noise are not
#: the same corners a frame later.  Leaves of 8-16 cm with their own shade and dark gaps
#: between them are corners that persist as the car approaches.
LEAF_HALF_LENGTH_M = (0.04, 0.08)
LEAF_HALF_WIDTH_M = (0.025, 0.045)
LEAF_SPACING_M = 0.06
#: Brightness of the litter in the shade between leaves, times the palette's mean colour.
LEAF_GAP_SHADE = 0.45


def leaf_carpet(rng: np.random.Generator, size: int, *, width_m: float,
                length_m: float, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB (float32, HxWx3) and coverage (bool, HxW) of a carpet of single leaves.

    Leaves are ellipses on a jittered grid in metres over the atlas (``cells x cells``
    strips of ``width_m`` across by ``length_m`` along), each with its own orientation,
    palette colour, brightness and a darker rim; where several overlap, the one drawn last
    (a random depth) is on top.  About 94 % of the surface is leaf; the rest is gap, which
    :func:`apply_road_cover` shows as leaf litter in shadow.
    """
    px_u = size / (cells * width_m)
    px_v = size / (cells * length_m)
    ny = int(np.ceil(size / px_v / LEAF_SPACING_M))
    nx = int(np.ceil(size / px_u / LEAF_SPACING_M))
    centre_y = ((np.arange(ny)[:, None] + rng.uniform(0, 1, (ny, nx))) * LEAF_SPACING_M
                ).astype(np.float32)
    centre_x = ((np.arange(nx)[None, :] + rng.uniform(0, 1, (ny, nx))) * LEAF_SPACING_M
                ).astype(np.float32)
    angle = rng.uniform(0, np.pi, (ny, nx))
    cos_a, sin_a = np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)
    inv_len = (1.0 / rng.uniform(*LEAF_HALF_LENGTH_M, (ny, nx))).astype(np.float32)
    inv_wid = (1.0 / rng.uniform(*LEAF_HALF_WIDTH_M, (ny, nx))).astype(np.float32)
    depth = rng.uniform(0, 1, (ny, nx)).astype(np.float32)
    palette = np.asarray(LEAF_COLOURS, np.float32)
    colour = palette[rng.integers(0, len(palette), (ny, nx))] * rng.uniform(
        0.65, 1.05, (ny, nx, 1)).astype(np.float32)
    y_m = ((np.arange(size) + 0.5) / px_v)[:, None].astype(np.float32)
    x_m = ((np.arange(size) + 0.5) / px_u)[None, :].astype(np.float32)
    iy = np.minimum((y_m / LEAF_SPACING_M).astype(np.int64), ny - 1)
    ix = np.minimum((x_m / LEAF_SPACING_M).astype(np.int64), nx - 1)
    best = np.full((size, size), -1.0, np.float32)
    out = np.zeros((size, size, 3), np.float32)
    colour = colour.reshape(-1, 3)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            leaf = np.clip(iy + dy, 0, ny - 1) * nx + np.clip(ix + dx, 0, nx - 1)
            oy = y_m - centre_y.ravel()[leaf]
            ox = x_m - centre_x.ravel()[leaf]
            c, s = cos_a.ravel()[leaf], sin_a.ravel()[leaf]
            along = (ox * c + oy * s) * inv_len.ravel()[leaf]
            across = (oy * c - ox * s) * inv_wid.ravel()[leaf]
            r2 = along * along + across * across
            d = depth.ravel()[leaf]
            top = (r2 < 1.0) & (d > best)
            # lit towards the tip, darker rim: a leaf's own gradient and outline
            shade = (np.float32(0.85) + np.float32(0.15) * along[top]) * np.where(
                r2[top] > 0.7, np.float32(0.75), np.float32(1.0))
            out[top] = colour[leaf[top]] * shade[:, None]
            best[top] = d[top]
    return out, best >= 0.0


def apply_road_cover(texture_rgb: np.ndarray, cover: RoadCover, rng: np.random.Generator,
                     shade: np.ndarray | None = None,
                     carpet: tuple[np.ndarray, np.ndarray] | None = None,
                     ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Blend wet / leaves / snow layers into a float RGB road texture (0..1, HxWx3).

    The noise fields are always drawn (all three, in a fixed order), so adding one layer does
    not change another layer's mask.  ``shade`` (HxW, from :func:`snow_shade`) darkens the
    snow where cars compacted it; ``carpet`` (from :func:`leaf_carpet`) is what the leaf
    layer shows, required when it covers anything.

    Returns:
        The new texture (float32) and the mask of each layer (``wet``, ``leaves``, ``snow``).
    """
    shape = texture_rgb.shape[:2]
    wet_noise = _noise(rng, shape, 2.6)      # large smooth puddles
    leaf_noise = _noise(rng, shape, 1.6)     # small scattered patches
    snow_noise = _noise(rng, shape, 2.5)     # drifts
    snow_grain = _noise(rng, shape, 0.4)
    out = np.array(texture_rgb, dtype=np.float32, copy=True)
    masks = {'wet': cover_mask(wet_noise, cover.wet),
             'leaves': cover_mask(leaf_noise, cover.leaves),
             'snow': cover_mask(snow_noise, cover.snow)}
    wet = masks['wet']
    out[wet] = out[wet] * WET_DARKENING + np.asarray(WET_SHEEN_RGB, np.float32)
    leaves = masks['leaves']
    if leaves.any():
        if carpet is None:
            raise WeatherError('road leaves need a leaf carpet (road_cover.leaf_carpet)')
        leaf_rgb, on_leaf = carpet
        litter = np.asarray(LEAF_COLOURS, np.float32).mean(axis=0) * LEAF_GAP_SHADE
        under = litter * (0.8 + 0.4 * leaf_noise[..., None])
        colour = np.where(on_leaf[..., None], leaf_rgb, under)
        out[leaves] = colour[leaves] * np.where(wet[leaves], 0.8, 1.0)[:, None]
    snow = masks['snow']
    if snow.any():
        grain = 0.93 + 0.07 * snow_grain[..., None]
        if shade is not None:
            grain = grain * shade[..., None]
        out[snow] = (np.asarray(SNOW_RGB, np.float32) * grain)[snow]
    return np.clip(out, 0.0, 1.0), masks


def road_material(cover: RoadCover, base: dict[str, float]) -> dict[str, float]:
    """Material properties for the covered road: wetter is shinier, snow is matte-bright.

    Each layer's properties are weighted by its fraction (layers overlapping in free-form
    weather are renormalised), the rest of the road keeps ``base``.
    """
    props = dict(base)
    total = cover.wet + cover.snow + cover.leaves
    if total <= 0.0:
        return props
    scale = 1.0 / max(1.0, total)
    dry = max(0.0, 1.0 - total)
    for key, default, wet, snow, leaves in (('specular', 0.15, 0.75, 0.25, 0.08),
                                            ('shininess', 0.2, 0.85, 0.15, 0.1)):
        layered = scale * (wet * cover.wet + snow * cover.snow + leaves * cover.leaves)
        props[key] = round(dry * props.get(key, default) + layered, 6)
    return props
