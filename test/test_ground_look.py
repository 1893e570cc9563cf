"""The calibrated terrain ground (issue 9): even grass, same layout as the detailed look."""

from __future__ import annotations

import cv2
import numpy as np

from vslam_weather_ros.sim import textures as tx

SIZE = 256  # the world uses 1024; the statistics below do not depend on it


def _variants(look: tx.GroundLook) -> list[np.ndarray]:
    return tx.terrain_ground_variants(np.random.default_rng(7), SIZE, 2, look)


def _luma(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(tx.to_uint8(img), cv2.COLOR_RGB2GRAY).astype(np.float32)


def _fine(img: np.ndarray) -> np.ndarray:
    luma = _luma(img)
    return luma - cv2.GaussianBlur(luma, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)


def test_calibrated_ground_has_about_half_the_texel_scale_contrast() -> None:
    """Texel-scale contrast is what gave ORB-SLAM3 a corner-rich meadow (terrain ~1.3x urban)."""
    for even, detailed in zip(_variants(tx.TERRAIN_GROUND), _variants(tx.DETAILED_GROUND)):
        assert _fine(even).std() < 0.6 * _fine(detailed).std()  # measured 0.55
        assert _fine(even).std() > 0.5  # not a flat colour: the grass still has grain


def test_the_look_changes_detail_not_layout() -> None:
    """The same random draws: soil patches and rocks stay where they were."""
    for even, detailed in zip(_variants(tx.TERRAIN_GROUND), _variants(tx.DETAILED_GROUND)):
        coarse = [cv2.GaussianBlur(_luma(i), (0, 0), 8.0, borderType=cv2.BORDER_REFLECT).ravel()
                  for i in (even, detailed)]
        assert np.corrcoef(*coarse)[0, 1] > 0.9


def test_ground_is_deterministic() -> None:
    a, b = _variants(tx.TERRAIN_GROUND), _variants(tx.TERRAIN_GROUND)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
