"""Fog and dust as an image hook: Koschmieder's law per pixel with the camera's own depth.

Each camera is processed with *its own* rendered depth, so a 3-D point gets the same
transmittance in the left and right image (its range differs by millimetres): the effect is a
property of the scene, not of the image, and stereo geometry is untouched.  No image-space noise
is added here; dust grain is a 3-D particle species (particles.py) for the same reason.

Hot path: everything that depends only on the image size (the planar-depth-to-range factor,
scratch buffers) is allocated once; per frame it is a handful of OpenCV passes, in place.
"""

from __future__ import annotations

import cv2
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.weather_model import Atmosphere


#: Lower clamp of ``-beta * range`` (see :meth:`AtmosphereHook.transmittance`).
MIN_EXPONENT = -30.0


def ray_range_factor(rig: StereoRig) -> np.ndarray:
    """Per-pixel ``sqrt(1 + u^2 + v^2)``: range along the ray = planar depth x factor.

    ``u, v`` are the normalised image coordinates of the pixel centre, ``((x + 0.5) - cx) / fx``.
    Returns float32 HxW.
    """
    u = (np.arange(rig.width, dtype=np.float64) + 0.5 - rig.cx) / rig.fx
    v = (np.arange(rig.height, dtype=np.float64) + 0.5 - rig.cy) / rig.fy
    return np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2).astype(np.float32)


class AtmosphereHook:
    """ImageHook applying ``I = J t + A (1 - t)``, ``t = exp(-beta * range)``, in place.

    Written as ``I = A + (J - A) t`` on a 3-channel float buffer: seven OpenCV passes, no
    allocation, ~2 ms per 800x600 image whether the medium is grey (fog) or coloured (dust,
    one beta per channel).  Sky pixels carry depth ``inf``, so ``t = 0`` and they become the
    airlight exactly.
    """

    def __init__(self, atmosphere: Atmosphere, rig: StereoRig) -> None:
        if not atmosphere.active:
            raise SceneError(
                'AtmosphereHook needs a medium with beta > 0 (clear weather has none)')
        self.atmosphere = atmosphere
        self.rig = rig
        shape = (rig.height, rig.width)
        self._factor = ray_range_factor(rig)
        self._range = np.empty(shape, np.float32)
        self._t = np.empty(shape + (3,), np.float32)
        self._diff = np.empty(shape + (3,), np.float32)
        self._neg_beta = tuple(-float(b) for b in atmosphere.beta_rgb) + (0.0,)
        air = np.clip(np.round(atmosphere.airlight_rgb), 0, 255)
        self._air = tuple(float(a) for a in air) + (0.0,)

    def transmittance(self, depth_m: np.ndarray) -> np.ndarray:
        """Per-channel transmittance for a planar depth image: HxWx3 float32, internal buffer."""
        if depth_m.shape != self._range.shape:
            raise SceneError(
                f'AtmosphereHook: depth image {depth_m.shape} does not match the rig '
                f'{self.rig.width}x{self.rig.height}')
        cv2.multiply(depth_m, self._factor, dst=self._range)
        cv2.merge([self._range, self._range, self._range], dst=self._t)
        cv2.multiply(self._t, self._neg_beta, dst=self._t)
        # exp(-30) ~ 1e-13 is black to 8 bits; deeper exponents give float denormals, which
        # make the following passes several times slower (dense dust at 100+ m).
        cv2.max(self._t, (MIN_EXPONENT,) * 4, dst=self._t)  # a bare float is (v, 0, 0, 0)
        cv2.exp(self._t, dst=self._t)
        return self._t

    def apply(self, rgb: np.ndarray, depth_m: np.ndarray, camera: str) -> None:
        """Attenuate ``rgb`` (uint8 HxWx3, RGB) in place using planar ``depth_m`` (inf = sky)."""
        del camera  # the same law for both cameras: only the depth differs
        t = self.transmittance(depth_m)
        cv2.subtract(rgb, self._air, dst=self._diff, dtype=cv2.CV_32F)
        cv2.multiply(self._diff, t, dst=self._diff)
        cv2.add(self._diff, self._air, dst=rgb, dtype=cv2.CV_8U)
