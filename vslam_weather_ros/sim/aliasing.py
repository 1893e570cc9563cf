"""How alike two views look to ORB: the measure behind "no perceptual aliasing" (issue 9).

Place recognition (DBoW2 in ORB-SLAM3) is fooled when two distant places produce the same
ORB descriptors: a texture repeating at a fixed period along the route does exactly that.
:func:`near_duplicate_fraction` counts, for the ORB descriptors of one image, the share that
has a near-identical descriptor (Hamming distance at most ``max_hamming`` of 256 bits) in the
other image.  Unrelated image content almost never comes that close (random ORB descriptors
differ in ~128 bits, nearest neighbours among 2000 in ~80), while the same texture patch seen
again does, whatever else is in view.  No ratio test on purpose: a texture repeating inside
one view would fail it, hiding exactly the aliasing this measures.
"""

from __future__ import annotations

import cv2
import numpy as np

#: ORB settings of the measurement (as ORB-SLAM3's extractor: 2000 features, 8 levels).
ORB_FEATURES = 2000


def orb_descriptors(rgb: np.ndarray, depth_m: np.ndarray | None = None,
                    max_depth_m: float = np.inf) -> np.ndarray:
    """ORB descriptors (N, 32) uint8 of an RGB image (empty (0, 32) when none).

    With ``depth_m`` (planar depth, H x W), only keypoints nearer than ``max_depth_m`` count:
    views 30 m apart then cover disjoint ground, and whatever they share is aliasing, not a
    far hill both of them really see.
    """
    orb = cv2.ORB_create(nfeatures=ORB_FEATURES)
    mask = None
    if depth_m is not None:
        mask = (depth_m < max_depth_m).astype(np.uint8) * 255
    _, desc = orb.detectAndCompute(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), mask)
    return desc if desc is not None else np.zeros((0, 32), np.uint8)


def near_duplicate_fraction(desc_a: np.ndarray, desc_b: np.ndarray,
                            max_hamming: int = 32) -> float:
    """Share of ``desc_a`` whose nearest descriptor in ``desc_b`` is within ``max_hamming``."""
    if len(desc_a) == 0 or len(desc_b) == 0:
        return 0.0
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    best = matcher.match(desc_a, desc_b)
    return float(np.mean([m.distance <= max_hamming for m in best])) if best else 0.0
