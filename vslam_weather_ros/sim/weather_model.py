"""What a weather level *means*: the AirSim intensities mapped onto physical quantities.

:class:`~vslam_weather_ros.weather.WeatherParams` holds eight numbers in [0, 1] because that is
AirSim's vocabulary.  The renderer needs physics instead: an extinction coefficient and an
airlight colour for fog and dust (Koschmieder's law), a density, size and velocity for each kind
of falling particle, a covered fraction for the road and scale factors for the lights.  This
module is the one place where that mapping lives, as plain numbers in frozen dataclasses, so the
documented table (``docs/weather.md``, :func:`level_table`) and the renderer cannot disagree.

The mapping, in short (levels are the AirSim intensities, 0..1):

* **fog**: meteorological optical range (visibility) from a per-level table, ``V = 600 m`` at
  0.25 (haze: the mountains still show), 100 m at 0.5, 60 m at 0.75, 35 m at 1.0,
  log-interpolated; below 0.25 the extinction falls linearly to zero.  ``beta = 2.996 / V``
  (5 % contrast threshold), the same for R, G and B (fog droplets are much larger than the
  wavelength), grey-white airlight.
* **dust**: 800 m at 0.25 and 600 m at 0.5 (the hills stay: the paper tracked terrain there),
  then it closes in, 100 m at 0.75 and 40 m at 1.0 (green channel); per-channel extinction
  stronger in blue than red, ochre airlight, dimmer warm sun and fine wind-blown grains as real
  3-D particles.  The table is calibrated so ORB-SLAM3 on our worlds shows the paper's Table 3
  pattern (docs/weather.md, "Calibration"): terrain is lost from dust 75 % on, urban never.
* **rain / snow**: a faint haze (``beta`` grows with intensity^0.63, the classic rain-rate law),
  overcast grey airlight and sky, dimmer sun; plus 3-D particles: rain streaks whose length is
  fall speed (9 m/s) x exposure (1/60 s), snow flakes drifting at ~1 m/s with wind and sway.
* **leaves**: flat, tumbling, autumn-coloured cards drifting down with the wind.
* **road_***: the covered fraction of the road texture equals the level exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from vslam_weather_ros.weather import WeatherParams

#: Koschmieder's constant: visibility is where contrast falls to 5 % (-ln 0.05 = 2.996).
KOSCHMIEDER = 2.996
#: Default camera exposure; AirSim's scene capture behaves like a ~1/60 s shutter for streaks.
DEFAULT_EXPOSURE_S = 1.0 / 60.0

#: Visibility (m) at the catalog levels 25/50/75/100 %, log-interpolated in between.  Calibrated
#: so ORB-SLAM3 on our worlds shows the paper's Table-3 pattern (docs/weather.md, "Calibration"):
#: fog 25 % is haze that still shows the mountains, 50 % thick fog that hides everything beyond
#: the nearest hills, 100 % dense fog; dust thins more slowly at first (25-50 % keep the hills:
#: the paper tracked terrain there) and then closes in (75-100 %: the paper lost terrain).
FOG_VISIBILITY_M = ((0.25, 600.0), (0.5, 100.0), (0.75, 60.0), (1.0, 35.0))
DUST_VISIBILITY_M = ((0.25, 800.0), (0.5, 600.0), (0.75, 100.0), (1.0, 40.0))
#: Dust extinction relative to the green channel: blue scattered more than red.
DUST_BETA_RGB = (0.80, 1.0, 1.30)
#: Visibility at intensity 1.0 of the haze that comes with rain and snow.
RAIN_VISIBILITY_M = 800.0
SNOW_VISIBILITY_M = 300.0

FOG_AIRLIGHT_RGB = (205.0, 208.0, 212.0)
DUST_AIRLIGHT_RGB = (178.0, 138.0, 92.0)
RAIN_AIRLIGHT_RGB = (150.0, 156.0, 163.0)
SNOW_AIRLIGHT_RGB = (212.0, 216.0, 222.0)


def log_visibility_m(level: float,
                     table: tuple[tuple[float, float], ...]) -> float:
    """Visibility of a fog-like medium at ``level``: log-interpolated in ``table``, inf at 0.

    ``table`` is ``((level, visibility_m), ...)`` in rising level from 0.25.  Between two rows
    the visibility changes by a constant factor per level step (extinction adds up like
    optical depth, so equal steps multiply transmittance).  Below the first row the
    *extinction* (not the visibility) goes linearly to zero so that the map is continuous and
    ``level = 0`` is exactly clear.
    """
    if level <= 0.0:
        return math.inf
    first_level, first_m = table[0]
    if level < first_level:
        return first_m * first_level / level
    for (l0, v0), (l1, v1) in zip(table, table[1:]):
        if level <= l1:
            return v0 * (v1 / v0) ** ((level - l0) / (l1 - l0))
    return table[-1][1]


def _haze_visibility_m(intensity: float, visibility_at_one_m: float) -> float:
    """Haze of falling precipitation: extinction ~ rate^0.63 (Atlas's rain-rate law)."""
    if intensity <= 0.0:
        return math.inf
    return visibility_at_one_m * intensity ** -0.63


@dataclass(frozen=True)
class Atmosphere:
    """Koschmieder medium: ``I = J t + A (1 - t)``, ``t = exp(-beta d)`` per colour channel.

    Attributes:
        beta_rgb: extinction coefficients (1/m) for R, G, B; all zero means no medium.
        airlight_rgb: colour of the medium at infinite distance, 0..255, RGB.
    """

    beta_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    airlight_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def active(self) -> bool:
        return max(self.beta_rgb) > 0.0

    @property
    def visibility_m(self) -> float:
        """Meteorological optical range of the green channel (what a human would quote)."""
        beta = self.beta_rgb[1]
        return KOSCHMIEDER / beta if beta > 0 else math.inf

    @property
    def grey(self) -> bool:
        """True when all channels share one extinction (one exp per pixel instead of three)."""
        return self.beta_rgb[0] == self.beta_rgb[1] == self.beta_rgb[2]


@dataclass(frozen=True)
class ParticleSpecies:
    """One kind of falling particle, rendered as real geoms in a box that follows the car.

    Attributes:
        kind: ``rain``, ``snow``, ``leaves`` or ``dust``.
        count: particles in the box (density = count / box volume).
        box_m: box size (x, y, z) in metres; its centre follows the car (see particles.py).
        size_m: geom half-sizes (MuJoCo convention for the geom type used by ``kind``).
        velocity_mps: mean world velocity (x, y, z), FLU (z up): fall + wind.
        sway_m: amplitude of the per-particle horizontal sway (snow, leaves).
        sway_hz: sway frequency.
        tumble_rad_s: angular rate of tumbling (leaves).
        rgba: base colour; leaves pick from :data:`LEAF_COLOURS` per particle.
        emission: MuJoCo emission, so thin streaks stay visible under a dim sun.
    """

    kind: str
    count: int
    box_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    sway_m: float = 0.0
    sway_hz: float = 0.0
    tumble_rad_s: float = 0.0
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    emission: float = 0.0

    @property
    def density_per_m3(self) -> float:
        return self.count / (self.box_m[0] * self.box_m[1] * self.box_m[2])


#: Autumn palette (RGB 0..1) the leaves are drawn from.
LEAF_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.80, 0.36, 0.08), (0.70, 0.18, 0.07), (0.88, 0.62, 0.12), (0.55, 0.33, 0.12),
    (0.62, 0.50, 0.10))

RAIN_FALL_MPS = 9.0
SNOW_FALL_MPS = 1.0
LEAF_FALL_MPS = 1.2
#: Wind (x, y) in the world frame, m/s; snow and leaves feel it, rain streaks lean with it.
WIND_MPS = (1.2, 0.8)
DUST_WIND_MPS = (6.0, 3.5)
#: Box around the car the particles live in (forward offset applied in particles.py).
PARTICLE_BOX_M = (14.0, 14.0, 7.0)
DUST_BOX_M = (10.0, 10.0, 5.0)
#: Particles in the box at intensity 1.0 (linear in intensity).  Chosen for what the camera
#: shows (streaks beyond ~15 m are sub-pixel), not to count real drops; see docs/weather.md.
MAX_COUNT = {'rain': 800, 'snow': 800, 'leaves': 200, 'dust': 300}


@dataclass(frozen=True)
class RoadCover:
    """Fractions of the road texture that are wet / snow-covered / leaf-covered (each exact)."""

    wet: float = 0.0
    snow: float = 0.0
    leaves: float = 0.0

    @property
    def active(self) -> bool:
        return self.wet > 0 or self.snow > 0 or self.leaves > 0


@dataclass(frozen=True)
class Lighting:
    """Scale factors applied to the compiled model's lights and headlight (lighting.py).

    Attributes:
        sun_scale: multiplies every light's diffuse and specular (the sun is behind clouds/dust).
        ambient_scale: multiplies ambient light (overcast skies are relatively more diffuse).
        tint_rgb: colour multiplied into diffuse and ambient (warm for dust, cool for rain).
    """

    sun_scale: float = 1.0
    ambient_scale: float = 1.0
    tint_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def active(self) -> bool:
        return (self.sun_scale, self.ambient_scale, self.tint_rgb) != (1.0, 1.0, (1.0, 1.0, 1.0))


@dataclass(frozen=True)
class WeatherModel:
    """Everything the renderer needs for one weather, derived from :class:`WeatherParams`."""

    weather: WeatherParams
    atmosphere: Atmosphere
    particles: tuple[ParticleSpecies, ...]
    road: RoadCover
    lighting: Lighting
    exposure_s: float


def _mix(parts: list[tuple[float, tuple[float, ...]]]) -> tuple[float, float, float]:
    total = sum(w for w, _ in parts)
    if total <= 0:
        return (0.0, 0.0, 0.0)
    return tuple(sum(w * c[i] for w, c in parts) / total for i in range(3))  # type: ignore


def atmosphere_for(weather: WeatherParams) -> Atmosphere:
    """Sum the extinction of every medium present; airlight is the extinction-weighted mix.

    Adding extinctions is exact for independent media (transmittances multiply); weighting the
    airlight by each medium's share of the scattering is the single-scattering approximation.
    """
    media: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = []
    for visibility_m, rel, airlight in (
            (log_visibility_m(weather.fog, FOG_VISIBILITY_M), (1.0, 1.0, 1.0), FOG_AIRLIGHT_RGB),
            (log_visibility_m(weather.dust, DUST_VISIBILITY_M), DUST_BETA_RGB,
             DUST_AIRLIGHT_RGB),
            (_haze_visibility_m(weather.rain, RAIN_VISIBILITY_M), (1.0, 1.0, 1.0),
             RAIN_AIRLIGHT_RGB),
            (_haze_visibility_m(weather.snow, SNOW_VISIBILITY_M), (1.0, 1.0, 1.0),
             SNOW_AIRLIGHT_RGB)):
        if math.isfinite(visibility_m):
            beta = KOSCHMIEDER / visibility_m
            media.append((tuple(beta * r for r in rel), airlight))  # type: ignore[arg-type]
    if not media:
        return Atmosphere()
    beta_rgb = tuple(sum(b[i] for b, _ in media) for i in range(3))
    airlight = _mix([(b[1], a) for b, a in media])
    return Atmosphere(beta_rgb=beta_rgb, airlight_rgb=airlight)  # type: ignore[arg-type]


def particles_for(weather: WeatherParams, exposure_s: float = DEFAULT_EXPOSURE_S,
                  ) -> tuple[ParticleSpecies, ...]:
    """Particle species for the falling parameters (and dust grain), density linear in level."""
    species: list[ParticleSpecies] = []
    wx, wy = WIND_MPS
    if weather.rain > 0:
        # A streak is the path of a drop during the exposure: box half-length = v*T/2.
        speed = math.sqrt(RAIN_FALL_MPS ** 2 + wx ** 2 + wy ** 2)
        species.append(ParticleSpecies(
            kind='rain', count=_count('rain', weather.rain), box_m=PARTICLE_BOX_M,
            size_m=(0.004, 0.004, 0.5 * speed * exposure_s),
            velocity_mps=(wx, wy, -RAIN_FALL_MPS), rgba=(0.82, 0.84, 0.88, 0.5),
            emission=0.35))
    if weather.snow > 0:
        species.append(ParticleSpecies(
            kind='snow', count=_count('snow', weather.snow), box_m=PARTICLE_BOX_M,
            size_m=(0.011, 0.011, 0.011), velocity_mps=(wx, wy, -SNOW_FALL_MPS),
            sway_m=0.35, sway_hz=0.4, rgba=(0.97, 0.97, 1.0, 1.0), emission=0.45))
    if weather.leaves > 0:
        species.append(ParticleSpecies(
            kind='leaves', count=_count('leaves', weather.leaves), box_m=PARTICLE_BOX_M,
            size_m=(0.045, 0.032, 0.0008), velocity_mps=(1.6 * wx, 1.6 * wy, -LEAF_FALL_MPS),
            sway_m=0.6, sway_hz=0.3, tumble_rad_s=3.0, rgba=(0.8, 0.4, 0.1, 1.0),
            emission=0.1))
    if weather.dust > 0:
        dx, dy = DUST_WIND_MPS
        # Grains fly with the wind: over one exposure each is a short horizontal streak.
        speed = math.sqrt(dx * dx + dy * dy + 0.3 ** 2)
        species.append(ParticleSpecies(
            kind='dust', count=_count('dust', weather.dust), box_m=DUST_BOX_M,
            size_m=(0.003, 0.003, 0.5 * speed * exposure_s), velocity_mps=(dx, dy, -0.3),
            sway_m=0.2, sway_hz=1.0, rgba=(0.52, 0.40, 0.26, 0.85), emission=0.2))
    return tuple(species)


def _count(kind: str, intensity: float) -> int:
    return max(1, int(round(MAX_COUNT[kind] * intensity)))


def lighting_for(weather: WeatherParams) -> Lighting:
    """Overcast and dimmer for rain/snow/fog, warm and dim for dust (clipped, never dark)."""
    cloud = max(weather.rain, weather.snow)
    sun = 1.0 - 0.5 * cloud - 0.35 * weather.fog - 0.45 * weather.dust
    sun = max(0.2, sun)
    ambient = 1.0 + 0.6 * cloud + 0.5 * weather.fog - 0.1 * weather.dust
    warm = (1.0, 0.86, 0.66)
    cool = (0.93, 0.96, 1.0)
    tint = tuple(
        (1.0 + weather.dust * (w - 1.0)) * (1.0 + cloud * (c - 1.0)) for w, c in zip(warm, cool))
    return Lighting(sun_scale=round(sun, 6), ambient_scale=round(ambient, 6),
                    tint_rgb=tuple(round(t, 6) for t in tint))  # type: ignore[arg-type]


def weather_model(weather: WeatherParams, *,
                  exposure_s: float = DEFAULT_EXPOSURE_S) -> WeatherModel:
    """The full physical description of ``weather`` (pure: same input, same output)."""
    return WeatherModel(
        weather=weather, atmosphere=atmosphere_for(weather),
        particles=particles_for(weather, exposure_s),
        road=RoadCover(wet=weather.road_wetness, snow=weather.road_snow,
                       leaves=weather.road_leaves),
        lighting=lighting_for(weather), exposure_s=exposure_s)


def level_table(levels: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)) -> list[dict[str, object]]:
    """Rows ``{parameter, level, meaning...}`` for the docs: what "fog 75 %" means."""
    rows: list[dict[str, object]] = []
    for name in ('fog', 'dust', 'rain', 'snow', 'leaves'):
        for level in levels:
            model = weather_model(WeatherParams().with_values(**{name: level}))
            row: dict[str, object] = {
                'parameter': name, 'level': level,
                'visibility_m': round(model.atmosphere.visibility_m, 1),
                'beta_rgb_per_km': tuple(round(1000 * b, 2) for b in model.atmosphere.beta_rgb),
                'sun_scale': model.lighting.sun_scale}
            for species in model.particles:
                row[f'{species.kind}_count'] = species.count
                row[f'{species.kind}_density_per_m3'] = round(species.density_per_m3, 3)
                row[f'{species.kind}_size_mm'] = tuple(round(2000 * s, 1)
                                                       for s in species.size_m)
                row[f'{species.kind}_fall_mps'] = -species.velocity_mps[2]
            rows.append(row)
    return rows
