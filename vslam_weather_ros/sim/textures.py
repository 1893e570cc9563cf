"""Procedural, seeded textures (uint8 RGB, H x W x 3): nothing is downloaded.

Visual SLAM lives on texture: ORB needs corners at several scales, stereo matching needs
non-repeating detail.  Every texture here is a sum of periodic 1/f noise (built in the Fourier
domain, so it tiles seamlessly when MuJoCo repeats it) plus a few hand-placed structures
(windows, slabs, tiles, lane markings).  All randomness comes from the ``rng`` passed in, so the
same seed gives the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Color = tuple[float, float, float]


def fbm(rng: np.random.Generator, size: int, *, beta: float = 2.0, low_cut: float = 1.0,
        ) -> np.ndarray:
    """Periodic fractal noise in [0, 1], shape (size, size), float32.

    Power spectrum ~ 1/f**beta: beta 2 is natural-looking (clouds, soil), lower is grainier.
    Built by inverse FFT of random phases, hence seamless when tiled.
    """
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.rfftfreq(size)[None, :] * size
    freq = np.sqrt(fx * fx + fy * fy)
    amp = np.where(freq >= low_cut, np.maximum(freq, 1e-6) ** (-beta / 2.0), 0.0)
    phase = rng.uniform(0.0, 2.0 * np.pi, amp.shape)
    spec = amp * np.exp(1j * phase) * rng.rayleigh(1.0, amp.shape)
    field = np.fft.irfft2(spec, s=(size, size))
    field -= field.min()
    peak = field.max()
    return (field / peak if peak > 0 else field).astype(np.float32)


def colorize(base: Color, field: np.ndarray, contrast: float) -> np.ndarray:
    """Float RGB image: ``base`` (0..1) modulated by ``field`` (0..1) with +-contrast."""
    scale = 1.0 + contrast * (2.0 * field[..., None] - 1.0)
    return np.asarray(base, np.float32)[None, None, :] * scale


def to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def mix(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per-pixel blend a*(1-w) + b*w, w (H, W) in [0, 1]."""
    w = weight[..., None]
    return a * (1.0 - w) + b * w


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def speckle(rng: np.random.Generator, size: int, density: float) -> np.ndarray:
    """Sparse bright/dark dots in [-1, 1] (gravel, pebbles): strong ORB corners."""
    out = np.zeros((size, size), np.float32)
    count = int(density * size * size)
    ys = rng.integers(0, size, count)
    xs = rng.integers(0, size, count)
    out[ys, xs] = rng.uniform(-1.0, 1.0, count).astype(np.float32)
    # 2x2 dots survive mip-mapping a little longer than single texels.
    return np.maximum(out, np.roll(out, 1, 0)) + np.minimum(out, np.roll(out, 1, 1))


def asphalt(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Dark grey asphalt with aggregate grain and patches (float RGB)."""
    img = colorize((0.30, 0.30, 0.31), fbm(rng, size, beta=2.2), 0.25)
    img *= 1.0 + 0.18 * (2.0 * fbm(rng, size, beta=0.6)[..., None] - 1.0)
    img += 0.12 * speckle(rng, size, 0.02)[..., None]
    return img


def grass(rng: np.random.Generator, size: int = 512, grain: float = 0.3) -> np.ndarray:
    """Lawn/field grass: green with yellow-brown patches and blade-scale ``grain`` (+-)."""
    base = colorize((0.24, 0.42, 0.14), fbm(rng, size, beta=2.4), 0.35)
    dry = colorize((0.45, 0.42, 0.22), fbm(rng, size, beta=2.0), 0.2)
    img = mix(base, dry, smoothstep(0.55, 0.8, fbm(rng, size, beta=2.6)))
    img *= 1.0 + grain * (2.0 * fbm(rng, size, beta=0.4)[..., None] - 1.0)
    return img


def concrete(rng: np.random.Generator, size: int = 256, slab_px: int = 64) -> np.ndarray:
    """Sidewalk: light concrete slabs with dark joints."""
    img = colorize((0.62, 0.61, 0.58), fbm(rng, size, beta=1.6), 0.18)
    joints = np.zeros((size, size), bool)
    joints[::slab_px, :] = True
    joints[:, ::slab_px] = True
    img[joints] *= 0.55
    img += 0.06 * speckle(rng, size, 0.01)[..., None]
    return img


def road(rng: np.random.Generator, *, size: int = 512, width_m: float = 10.0,
         length_m: float = 20.0) -> np.ndarray:
    """Two-lane road strip: asphalt, white edge lines, dashed yellow centre line.

    The image's columns run across the road (``width_m``) and rows along it (``length_m``),
    one full dash period per image so the texture repeats seamlessly along a leg.
    """
    img = asphalt(rng, size)
    u = (np.arange(size) + 0.5) / size * width_m - width_m / 2.0  # across, metres
    v = (np.arange(size) + 0.5) / size * length_m                 # along, metres
    edge = (np.abs(np.abs(u) - (width_m / 2.0 - 0.6)) < 0.08)
    centre = (np.abs(u) < 0.08)[None, :] & ((v % 10.0) < 4.0)[:, None]
    wear = 0.85 + 0.15 * fbm(rng, size, beta=1.2)[..., None]
    img[:, edge] = (np.array([0.85, 0.85, 0.82]) * wear[:, edge])
    img[centre] = np.array([0.86, 0.70, 0.18]) * wear[centre]
    return img


def _stamp_ellipse(img: np.ndarray, cy: float, cx: float, ry: float, rx: float,
                   value: np.ndarray, weight: float = 1.0) -> None:
    """Blend ``value`` (RGB) into ``img`` inside an axis-aligned ellipse (pixels)."""
    h, w = img.shape[:2]
    y0, y1 = max(int(cy - ry) - 1, 0), min(int(cy + ry) + 2, h)
    x0, x1 = max(int(cx - rx) - 1, 0), min(int(cx + rx) + 2, w)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0
    region = img[y0:y1, x0:x1]
    region[inside] = region[inside] * (1.0 - weight) + value * weight


def road_variant(rng: np.random.Generator, *, size: int = 512, width_m: float = 10.0,
                 length_m: float = 20.0) -> np.ndarray:
    """One road strip variant: :func:`road` plus its own repairs, cracks, tyre marks, manhole.

    Every 10 m of the strip holds one centre dash, placed and sized on its own
    (:func:`centre_dash_mask`), so a strip reversed along the road is still a road with one
    dash per 10 m, and the markings are symmetric across it, so a mirrored strip is a valid
    road too.
    """
    img = asphalt(rng, size)
    px_u = size / width_m
    px_v = size / length_m
    u = (np.arange(size) + 0.5) / px_u - width_m / 2.0
    v = (np.arange(size) + 0.5) / px_v
    # Repair patches: darker or lighter rectangles of fresher asphalt.
    fresh = asphalt(rng, size) * 0.9
    for _ in range(int(rng.integers(1, 4))):
        h = int(rng.uniform(0.8, 4.0) * px_v)
        w = int(rng.uniform(0.8, 3.5) * px_u)
        y0 = int(rng.integers(0, size - h))
        x0 = int(rng.integers(0, size - w))
        img[y0:y0 + h, x0:x0 + w] = fresh[y0:y0 + h, x0:x0 + w] * rng.uniform(0.88, 1.15)
    # Cracks: thin dark random walks.
    for _ in range(int(rng.integers(3, 8))):
        y, x = rng.uniform(0, size, 2)
        heading = rng.uniform(0, 2 * np.pi)
        for _ in range(int(rng.integers(20, 90))):
            heading += rng.normal(0.0, 0.35)
            y = (y + 2.0 * np.sin(heading)) % size
            x = (x + 2.0 * np.cos(heading)) % size
            img[int(y), int(x)] *= 0.45
            img[int(y), (int(x) + 1) % size] *= 0.6
    # Tyre marks: faint dark streaks along the wheel paths of both lanes.
    for lane in (-2.5, 2.5):
        for wheel in (-0.8, 0.8):
            if rng.uniform() < 0.5:
                continue
            centre = int((lane + wheel + width_m / 2.0) * px_u)
            y0 = int(rng.integers(0, size // 2))
            y1 = min(size, y0 + int(rng.uniform(3.0, 12.0) * px_v))
            img[y0:y1, max(centre - 4, 0):centre + 4] *= rng.uniform(0.8, 0.92)
    if rng.uniform() < 0.5:  # a manhole cover in one lane
        cy = rng.uniform(0.1, 0.9) * size
        cx = (rng.choice([-2.5, 2.5]) + rng.uniform(-0.8, 0.8) + width_m / 2.0) * px_u
        r = 0.35
        _stamp_ellipse(img, cy, cx, r * px_v, r * px_u, np.array([0.2, 0.2, 0.21]))
        _stamp_ellipse(img, cy, cx, 0.8 * r * px_v, 0.8 * r * px_u,
                       np.array([0.33, 0.33, 0.34]))
    edge = (np.abs(np.abs(u) - (width_m / 2.0 - 0.6)) < 0.08)
    dash_along, dash_paint = centre_dash_mask(rng, v)
    centre = (np.abs(u) < 0.08)[None, :] & dash_along[:, None]
    wear = 0.85 + 0.15 * fbm(rng, size, beta=1.2)[..., None]
    img[:, edge] = (np.array([0.85, 0.85, 0.82]) * wear[:, edge])
    alpha = np.broadcast_to(dash_paint[:, None], centre.shape)[centre][:, None]
    img[centre] = img[centre] * (1.0 - alpha) + np.array([0.86, 0.70, 0.18]) * wear[centre] * alpha
    return img


#: Centre dashes: one per 10 m, its middle 5 +- 1.2 m into the 10 m, 3.0-4.6 m long, paint
#: 65-100 % covering.  A fixed 4 m dash every 10 m let ORB-SLAM3 close false loops in fog
#: at whole multiples of 10 m along one street, where the dash corners were the only strong
#: near features left (the jumps in urban_fog_100: 70 m on one run).
DASH_PERIOD_M = 10.0
DASH_CENTRE_JITTER_M = 1.2
DASH_LENGTH_RANGE_M = (3.0, 4.6)
DASH_PAINT_RANGE = (0.65, 1.0)


def centre_dash_mask(rng: np.random.Generator, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where along ``v`` (metres) a centre dash is painted, and how opaque its paint is.

    Each :data:`DASH_PERIOD_M` holds one dash kept inside it, so the strip can be cut,
    reversed and joined at any multiple of 10 m and still show one dash per 10 m, while the
    spacing between consecutive dashes varies by metres.
    """
    along = np.zeros(v.shape, bool)
    paint = np.zeros(v.shape, np.float32)
    for k in range(int(np.ceil(v.max() / DASH_PERIOD_M))):
        length = rng.uniform(*DASH_LENGTH_RANGE_M)
        middle = k * DASH_PERIOD_M + DASH_PERIOD_M / 2.0 + rng.uniform(
            -DASH_CENTRE_JITTER_M, DASH_CENTRE_JITTER_M)
        inside = np.abs(v - middle) < length / 2.0
        along |= inside
        paint[inside] = rng.uniform(*DASH_PAINT_RANGE)
    return along, paint


def atlas(images: list[np.ndarray], columns: int) -> np.ndarray:
    """Images of one size laid out row-major in a ``columns``-wide grid (float RGB)."""
    h, w = images[0].shape[:2]
    rows = -(-len(images) // columns)
    out = np.zeros((rows * h, columns * w, 3), np.float32)
    for i, img in enumerate(images):
        r, c = divmod(i, columns)
        out[r * h:(r + 1) * h, c * w:(c + 1) * w] = img
    return out


Rect = tuple[float, float, float, float]


def pack_atlas(images: dict[str, np.ndarray], width: int = 2048,
               gutter: int = 4) -> tuple[np.ndarray, dict[str, Rect]]:
    """Shelf-pack float RGB images into one atlas; returns it and each image's (u0, v0, u1, v1).

    Each image gets a ``gutter`` of its own edge texels around it, so mip-mapping blends a
    little of itself rather than of its neighbour at its border.  Insertion order and sizes
    alone decide the layout (deterministic).
    """
    placed = {}
    x = y = row_h = 0
    for name, img in sorted(images.items(), key=lambda kv: (-kv[1].shape[0], kv[0])):
        h, w = img.shape[0] + 2 * gutter, img.shape[1] + 2 * gutter
        if x + w > width:
            x, y, row_h = 0, y + row_h, 0
        placed[name] = (x, y)
        x += w
        row_h = max(row_h, h)
    height = y + row_h
    out = np.zeros((height, width, 3), np.float32)
    rects = {}
    for name, (x, y) in placed.items():
        img = images[name]
        h, w = img.shape[:2]
        out[y:y + h + 2 * gutter, x:x + w + 2 * gutter] = np.pad(
            img, ((gutter, gutter), (gutter, gutter), (0, 0)), mode='edge')
        x0, y0 = x + gutter, y + gutter
        rects[name] = (x0 / width, y0 / height, (x0 + w) / width, (y0 + h) / height)
    return out, rects


def solid(color: Color, size: int = 8) -> np.ndarray:
    """A plain colour swatch (for atlases: plain-coloured parts share a textured material)."""
    return np.tile(np.asarray(color, np.float32), (size, size, 1))


def siding(rng: np.random.Generator, wall: Color, size: int = 256) -> np.ndarray:
    """Plain painted wall with horizontal siding boards (gables, garages)."""
    img = colorize(wall, fbm(rng, size, beta=1.8), 0.12)
    img *= 1.0 + 0.08 * (2.0 * fbm(rng, size, beta=0.5)[..., None] - 1.0)
    img[::8, :] *= 0.88
    return img


def facade(rng: np.random.Generator, wall: Color, *, size: int = 256, floors: int = 2,
           columns: int = 3, trim: Color = (0.92, 0.92, 0.9)) -> np.ndarray:
    """House wall with a grid of framed windows (each face of a box gets one copy)."""
    img = siding(rng, wall, size)
    glass = colorize((0.22, 0.28, 0.36), fbm(rng, size, beta=2.0), 0.45)
    cell_h = size // floors
    cell_w = size // columns
    for f in range(floors):
        for c in range(columns):
            if rng.uniform() < 0.12:
                continue
            h = int(cell_h * rng.uniform(0.42, 0.55))
            w = int(cell_w * rng.uniform(0.45, 0.6))
            y0 = f * cell_h + (cell_h - h) // 2
            x0 = c * cell_w + (cell_w - w) // 2
            img[y0 - 4:y0 + h + 4, x0 - 4:x0 + w + 4] = trim
            img[y0:y0 + h, x0:x0 + w] = glass[y0:y0 + h, x0:x0 + w]
            # Muntins: a cross in each window.
            img[y0 + h // 2 - 1:y0 + h // 2 + 1, x0:x0 + w] = trim
            img[y0:y0 + h, x0 + w // 2 - 1:x0 + w // 2 + 1] = trim
    return img


def roof_tiles(rng: np.random.Generator, color: Color, size: int = 256) -> np.ndarray:
    """Shingle rows with staggered joints."""
    img = colorize(color, fbm(rng, size, beta=1.5), 0.25)
    row = 16
    for y in range(0, size, row):
        img[y:y + 2, :] *= 0.6
        offset = (y // row % 2) * 12
        img[y:y + row, offset::24] *= 0.75
    return img


def bark(rng: np.random.Generator, size: int = 128) -> np.ndarray:
    noise = fbm(rng, size, beta=1.2)
    streaks = np.repeat(fbm(rng, size, beta=1.0)[:1, :], size, axis=0)
    return colorize((0.33, 0.24, 0.16), 0.5 * noise + 0.5 * streaks, 0.45)


def foliage(rng: np.random.Generator, color: Color, size: int = 256) -> np.ndarray:
    """Leaf clumps: high-contrast blotches, the dominant texture of the forest ring."""
    blobs = fbm(rng, size, beta=1.4)
    img = colorize(color, blobs, 0.55)
    img += 0.12 * speckle(rng, size, 0.03)[..., None]
    return img


def wood_fence(rng: np.random.Generator, size: int = 256, boards: int = 16) -> np.ndarray:
    img = colorize((0.55, 0.42, 0.28), fbm(rng, size, beta=1.3), 0.3)
    img[:, ::size // boards] *= 0.45
    return img


def soil(rng: np.random.Generator, size: int = 512, pebbles: float = 0.15) -> np.ndarray:
    """Bare brown soil with ``pebbles`` (+- brightness of sparse dots)."""
    img = colorize((0.42, 0.33, 0.22), fbm(rng, size, beta=2.0), 0.35)
    img += pebbles * speckle(rng, size, 0.03)[..., None]
    return img


def rock(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Grey rock with cracks (thresholded ridged noise)."""
    img = colorize((0.50, 0.49, 0.47), fbm(rng, size, beta=1.8), 0.4)
    ridges = 1.0 - np.abs(2.0 * fbm(rng, size, beta=2.0) - 1.0)
    img *= (1.0 - 0.5 * smoothstep(0.93, 0.99, ridges))[..., None]
    img += 0.1 * speckle(rng, size, 0.02)[..., None]
    return img


def terrain_ground(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Rough-terrain ground: grass fields with soil patches and rock outcrops.

    Made at 1024 px and repeated every ~22.5 m: ~2.2 cm per texel, so the ground near the car
    stays sharp (ORB features) while mip-mapping calms the distance.  The same bytes as the
    first of :func:`terrain_ground_variants` (same draws, same order).
    """
    return terrain_ground_variants(rng, size, 1)[0]


@dataclass(frozen=True)
class GroundLook:
    """How much fine detail the rough-terrain ground has: what makes terrain hard for SLAM.

    The paper's terrain (AirSim TrapCam) is a field of even grass: few strong corners near
    the car, most of them on far hills, which is why ORB-SLAM3's error there is ~12x the
    suburb's.  Every value scales a fine-scale term of :func:`terrain_ground_variants`
    (the random draws stay the same, so the layout of patches does not move):

    Attributes:
        grass_grain: +- brightness of blade-scale grass grain.
        soil_pebbles: +- brightness of pebbles in bare soil patches.
        tufts: +- brightness of sparse dark/bright tufts over everything.
        grain: +- brightness of texel-scale grain over everything.
        soil_edge: smoothstep width of soil-patch borders (wider = softer, fewer corners).
    """

    grass_grain: float = 0.3
    soil_pebbles: float = 0.15
    tufts: float = 0.25
    grain: float = 0.22
    soil_edge: float = 0.13


#: Before the calibration to the paper's Table 3 (issue 9): grainy, corner-rich ground.
DETAILED_GROUND = GroundLook()
#: The calibrated look: even grass, soft soil patches (docs/weather.md, "calibration").
TERRAIN_GROUND = GroundLook(grass_grain=0.08, soil_pebbles=0.05, tufts=0.06, grain=0.06,
                            soil_edge=0.3)


def terrain_ground_variants(rng: np.random.Generator, size: int = 1024, count: int = 4,
                            look: GroundLook = TERRAIN_GROUND) -> list[np.ndarray]:
    """``count`` different rough-terrain ground textures (float RGB) for per-region variety.

    The grass, soil and rock bases are shared (they cost most of the time); each variant has
    its own soil/rock/dry masks, tufts and grain, so the structure ORB sees differs.
    """
    g = grass(rng, size, look.grass_grain)
    s = soil(rng, size, look.soil_pebbles)
    r = rock(rng, size)
    out = []
    for _ in range(count):
        soil_mask = smoothstep(0.55, 0.55 + look.soil_edge, fbm(rng, size, beta=2.3))
        rock_mask = smoothstep(0.7, 0.8, fbm(rng, size, beta=2.5))
        img = mix(mix(g, s, soil_mask), r, rock_mask)
        dry = colorize((0.46, 0.44, 0.28), fbm(rng, size, beta=2.2), 0.25)
        img = mix(img, dry, 0.45 * smoothstep(0.35, 0.75, fbm(rng, size, beta=2.8)))
        img *= 1.0 + look.tufts * speckle(rng, size, 0.02)[..., None]
        img *= 1.0 + look.grain * (2.0 * fbm(rng, size, beta=0.3)[..., None] - 1.0)
        out.append(img)
    return out


def mountain(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Distant mountain flank: rock with snowy and green streaks."""
    r = rock(rng, size)
    green = colorize((0.25, 0.33, 0.18), fbm(rng, size, beta=2.0), 0.3)
    return mix(r, green, smoothstep(0.45, 0.6, fbm(rng, size, beta=2.2)))
