"""Road cover: exact covered fractions, measured on the texture and in the built world."""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pytest

from vslam_weather_ros.errors import WeatherError
from vslam_weather_ros.sim import textures as tx
from vslam_weather_ros.sim.road_cover import (apply_road_cover, cover_mask, GRIT_PER_M2,
                                              GRIT_SHADE, leaf_carpet, road_material,
                                              SLUSH_SHADE, snow_shade, TRACK_OFFSETS_M,
                                              TRACK_SHADE, wheel_tracks)
from vslam_weather_ros.sim.weather_model import RoadCover
from vslam_weather_ros.sim.world import build_world
from vslam_weather_ros.weather import WeatherParams

LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _base(size: int = 256) -> np.ndarray:
    return tx.road(np.random.default_rng(0), size=size, width_m=10.0, length_m=20.0)


def _measured(layer: str, base: np.ndarray, out: np.ndarray) -> float:
    """Covered fraction judged from the pixels alone (not from the masks)."""
    lum_b, lum_o = base.mean(axis=2), out.mean(axis=2)
    if layer == 'wet':
        return float(np.mean(lum_o < 0.85 * lum_b))
    if layer == 'snow':  # bright (compacted tracks included), blue-white, not the asphalt
        return float(np.mean((out.min(axis=2) > 0.45) & (out[..., 2] > out[..., 0])
                             & (np.abs(out - base).max(axis=2) > 0.02)))
    # leaves: saturated warm colour where the asphalt/markings were not
    changed = np.abs(out - base).max(axis=2) > 0.02
    return float(np.mean((out[..., 0] - out[..., 2] > 0.12) & changed))


def test_cover_mask_is_exact() -> None:
    noise = np.random.default_rng(1).random((64, 64))
    for level in LEVELS:
        assert cover_mask(noise, level).sum() == round(level * 64 * 64)
    with pytest.raises(WeatherError, match='outside'):
        cover_mask(noise, 1.5)


@pytest.mark.parametrize('layer', ['wet', 'snow', 'leaves'])
def test_measured_fraction_within_5_percent(layer: str) -> None:
    base = _base()
    shade = snow_shade(np.random.default_rng(6), base.shape[0], 1, width_m=10.0,
                       length_m=20.0, segment_m=10.0)
    carpet = leaf_carpet(np.random.default_rng(7), base.shape[0], width_m=10.0,
                         length_m=20.0, cells=1)
    for level in LEVELS:
        out, masks = apply_road_cover(base, RoadCover(**{layer: level}),
                                      np.random.default_rng(5), shade, carpet)
        assert masks[layer].mean() == pytest.approx(level, abs=1e-3)
        measured = _measured(layer, base, out)
        assert abs(measured - level) <= 0.05, (layer, level, measured)


def test_the_leaf_carpet_is_leaves_not_texel_noise() -> None:
    """Leaves 8-16 cm long: most neighbouring texels (2 x 4 cm) lie on the same leaf.

    Per-texel colour noise, the carpet before 2026-12-22, cost ORB-SLAM3 1.4x clear
    weather on urban_leaves_100's first 1200 frames; its neighbours agreed by chance only.
    """
    rgb, on_leaf = leaf_carpet(np.random.default_rng(1), 512, width_m=10.0, length_m=20.0,
                               cells=1)
    assert 0.85 < on_leaf.mean() < 0.98  # a carpet, with gaps between the leaves
    shuffled = np.random.default_rng(2).permutation(rgb.reshape(-1, 3)).reshape(rgb.shape)
    by_chance = np.abs(shuffled[:, 1:] - shuffled[:, :-1]).mean()
    across = np.abs(rgb[:, 1:] - rgb[:, :-1]).mean() / by_chance
    along = np.abs(rgb[1:] - rgb[:-1]).mean() / by_chance
    # measured 0.59 / 0.84; the per-texel carpet: 0.94 / 0.94
    assert across < 0.7 and along < 0.9, (across, along)
    again, _ = leaf_carpet(np.random.default_rng(1), 512, width_m=10.0, length_m=20.0,
                           cells=1)
    assert np.array_equal(rgb, again)
    with pytest.raises(WeatherError, match='leaf carpet'):
        apply_road_cover(_base(64), RoadCover(leaves=0.5), np.random.default_rng(0))


def test_layers_are_seeded_and_independent() -> None:
    base = _base(128)
    a, ma = apply_road_cover(base, RoadCover(wet=0.5), np.random.default_rng(3))
    b, _ = apply_road_cover(base, RoadCover(wet=0.5), np.random.default_rng(3))
    c, mc = apply_road_cover(base, RoadCover(wet=0.5, snow=0.25), np.random.default_rng(3))
    assert np.array_equal(a, b)
    assert np.array_equal(ma['wet'], mc['wet'])  # adding snow does not move the puddles
    d, _ = apply_road_cover(base, RoadCover(wet=0.5), np.random.default_rng(4))
    assert not np.array_equal(a, d)


def test_wet_road_is_darker_and_shinier() -> None:
    dry = road_material(RoadCover(), {'specular': 0.15, 'shininess': 0.2})
    wet = road_material(RoadCover(wet=1.0), {'specular': 0.15, 'shininess': 0.2})
    assert wet['specular'] > 2 * dry['specular'] and wet['shininess'] > dry['shininess']
    base = _base(128)
    out, _ = apply_road_cover(base, RoadCover(wet=1.0), np.random.default_rng(0))
    assert out.mean() < 0.7 * base.mean()


def _texture(model: mujoco.MjModel, name: str) -> np.ndarray:
    tex = model.texture(name)
    adr, h, w, c = int(tex.adr[0]), int(tex.height[0]), int(tex.width[0]), int(tex.nchannel[0])
    return model.tex_data[adr:adr + h * w * c].reshape(h, w, c)


def test_built_world_road_cover_and_other_textures_untouched() -> None:
    clear = build_world('urban', seed=4).spec.compile()
    wet = build_world('urban', seed=4, weather=WeatherParams(road_wetness=0.5)).spec.compile()
    road_clear = _texture(clear, 'road').astype(np.float32) / 255.0
    road_wet = _texture(wet, 'road').astype(np.float32) / 255.0
    measured = _measured('wet', road_clear, road_wet)
    assert abs(measured - 0.5) <= 0.05, measured
    for name in ('grass', 'sidewalk', 'house_atlas'):
        assert np.array_equal(_texture(clear, name), _texture(wet, name)), name
    mat_clear = clear.material('road')
    mat_wet = wet.material('road')
    assert mat_wet.specular[0] > mat_clear.specular[0]


def test_snow_tracks_join_at_every_cut_and_wander_between() -> None:
    """At the 10 m cuts of the road mesh each wheel track is at its lane offset (so reversed
    or mirrored pieces join); in between it wanders; the spots and tracks cover a minority."""
    u = (np.arange(1000) + 0.5) / 1000 * 10.0 - 5.0
    v = np.array([0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0])
    wandered = []
    for seed in range(6):
        strip = wheel_tracks(np.random.default_rng(seed), u, v, segment_m=10.0)
        for row, v_m in enumerate(v):
            for offset in TRACK_OFFSETS_M:
                cols = (np.abs(u - offset) < 0.5) & (strip[row] < 1.0)
                if not cols.any():
                    continue  # a fresh-snow break
                centre = float(u[cols].mean())
                if v_m % 10.0 == 0.0:
                    assert abs(centre - offset) < 0.011, (seed, v_m, offset, centre)
                else:
                    wandered.append(abs(centre - offset))
    assert max(wandered) > 0.03  # the tracks are not ruler-straight
    shade = snow_shade(np.random.default_rng(2), 768, 3, width_m=10.0, length_m=20.0,
                       segment_m=10.0)
    dark = shade < 0.9
    assert 0.04 < dark.mean() < 0.25, dark.mean()
    assert not np.array_equal(shade[:256, :256], shade[:256, 256:512])  # strips differ
    assert shade.min() >= min(TRACK_SHADE[0] - 0.05, SLUSH_SHADE[0], GRIT_SHADE[0]) - 1e-6
    assert shade.max() == 1.0


def test_snow_has_grit_flecks_and_broken_tracks() -> None:
    """Corners on a white road: with smooth straight tracks only, ORB-SLAM3 was 4.3x clear
    air on urban_snow_100 (the edges along the motion pin nothing); grit and breaks fixed it."""
    shade = snow_shade(np.random.default_rng(5), 1024, 2, width_m=10.0, length_m=20.0,
                       segment_m=10.0)
    dark = (shade <= GRIT_SHADE[1]).astype(np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    px_area_m2 = (10.0 / 512) * (20.0 / 512)
    flecks = [a for a in stats[1:, cv2.CC_STAT_AREA] if a * px_area_m2 < 0.006]  # < ~8 cm
    per_m2 = len(flecks) / (4 * 10.0 * 20.0)
    print('grit flecks per m2', per_m2)
    assert 0.5 * GRIT_PER_M2 <= per_m2 <= 1.2 * GRIT_PER_M2, per_m2
    u = (np.arange(512) + 0.5) / 512 * 10.0 - 5.0
    v = (np.arange(2000) + 0.5) / 100.0            # 20 m at 1 cm
    strip = wheel_tracks(np.random.default_rng(6), u, v, segment_m=10.0)
    for offset in TRACK_OFFSETS_M:
        on = (strip[:, np.argmin(np.abs(u - offset))] < 1.0).astype(int)
        assert np.count_nonzero(np.diff(on) == 1) >= 2, offset   # broken at least twice
