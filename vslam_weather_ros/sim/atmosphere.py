"""Fog and dust as an image hook: Koschmieder's law per pixel with the camera's own depth.

Each camera is processed with *its own* rendered depth, so a 3-D point gets the same
transmittance in the left and right image (its range differs by millimetres): the effect is a
property of the scene, not of the image, and stereo geometry is untouched.  No image-space noise
is added here; dust grain is a 3-D particle species (particles.py) for the same reason.

Hot path: everything that depends only on the image size (the planar-depth-to-range factor, the
airlight image, scratch buffers) is allocated once; per frame it is one multiply, one exp per
distinct extinction coefficient and one ``cv2.blendLinear`` per channel group, in place.
"""

from __future__ import annotations

import cv2
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.weather_model import Atmosphere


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

    Sky pixels carry depth ``inf``, so ``t = 0`` and they become the airlight exactly.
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
        betas = atmosphere.beta_rgb
        # One transmittance map per distinct beta (grey fog: one exp, dust: three).
        self._groups: list[tuple[float, list[int]]] = []
        for channel, beta in enumerate(betas):
            for group_beta, channels in self._groups:
                if group_beta == beta:
                    channels.append(channel)
                    break
            else:
                self._groups.append((float(beta), [channel]))
        self._t = [np.empty(shape, np.float32) for _ in self._groups]
        self._one_minus_t = [np.empty(shape, np.float32) for _ in self._groups]
        air = np.clip(np.round(atmosphere.airlight_rgb), 0, 255).astype(np.uint8)
        self._air_rgb = np.empty(shape + (3,), np.uint8)
        self._air_rgb[:] = air
        self._air_channel = [np.full(shape, air[c], np.uint8) for c in range(3)]
        self._channel = [np.empty(shape, np.uint8) for _ in range(3)]

    def transmittance(self, depth_m: np.ndarray) -> list[np.ndarray]:
        """Transmittance maps (one per distinct beta), computed into internal buffers."""
        if depth_m.shape != self._range.shape:
            raise SceneError(
                f'AtmosphereHook: depth image {depth_m.shape} does not match the rig '
                f'{self.rig.width}x{self.rig.height}')
        cv2.multiply(depth_m, self._factor, dst=self._range)
        for (beta, _), t, omt in zip(self._groups, self._t, self._one_minus_t):
            cv2.multiply(self._range, -beta, dst=t)
            cv2.exp(t, dst=t)
            np.subtract(np.float32(1.0), t, out=omt)
        return self._t

    def apply(self, rgb: np.ndarray, depth_m: np.ndarray, camera: str) -> None:
        """Attenuate ``rgb`` (uint8 HxWx3, RGB) in place using planar ``depth_m`` (inf = sky)."""
        del camera  # the same law for both cameras: only the depth differs
        self.transmittance(depth_m)
        if len(self._groups) == 1:
            cv2.blendLinear(rgb, self._air_rgb, self._t[0], self._one_minus_t[0], dst=rgb)
            return
        cv2.split(rgb, self._channel)
        for (_, channels), t, omt in zip(self._groups, self._t, self._one_minus_t):
            for c in channels:
                cv2.blendLinear(self._channel[c], self._air_channel[c], t, omt,
                                dst=self._channel[c])
        cv2.merge(self._channel, dst=rgb)
