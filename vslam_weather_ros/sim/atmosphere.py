"""Fog and dust as an image hook: Koschmieder's law per pixel with the camera's own depth.

Each camera is processed with *its own* rendered depth, so a 3-D point gets the same
transmittance in the left and right image (its range differs by millimetres): the effect is a
property of the scene, not of the image, and stereo geometry is untouched.  No image-space noise
is added here; dust grain is a 3-D particle species (particles.py) for the same reason.

Hot path: everything that depends only on the image size (the planar-depth-to-range factor,
scratch buffers) is allocated once; per frame it is a handful of OpenCV passes, in place, over
horizontal strips of the image so that each strip's float buffers stay in the CPU cache.  A grey
medium (fog, rain and snow haze: one beta for all channels) takes one ``exp`` per pixel instead
of three.  Every pass is the same OpenCV element-wise operation on the same float32 values as
the plain seven-pass version, so the bytes are identical to it (``test_atmosphere`` checks).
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

    Written as ``I = A + (J - A) t`` in float32: range, exponent (clamped), ``exp``, then the
    blend on a 3-channel float buffer and one rounding conversion back to uint8.  ~1.8 ms per
    800x600 image for a grey medium on this CPU (3.4 ms before the strips and the one-channel
    exponent).  Sky pixels carry depth ``inf``, so ``t = exp(-30)`` and they become the airlight
    exactly whatever colour they had: the renderer need not paint a sky under this hook
    (:attr:`replaces_sky`).
    """

    #: Rows per strip: 800x600 in 10 strips (60 rows, ~0.6 MB of float buffers) measured best.
    STRIP_ROWS = 60
    #: Sky pixels (depth ``inf``) come out as the airlight whatever their input colour.
    replaces_sky = True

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
        self._grey = atmosphere.grey
        # A bare float scalar is (v, 0, 0, 0) to OpenCV: on one channel that is the value.
        self._neg_beta = tuple(-float(b) for b in atmosphere.beta_rgb) + (0.0,)
        air = np.clip(np.round(atmosphere.airlight_rgb), 0, 255)
        self._air = tuple(float(a) for a in air) + (0.0,)
        self._air_row = np.ascontiguousarray(
            np.broadcast_to(air.astype(np.uint8), (rig.width, 3)))
        self._strips = [slice(r, min(r + self.STRIP_ROWS, rig.height))
                        for r in range(0, rig.height, self.STRIP_ROWS)]

    def _check(self, depth_m: np.ndarray) -> None:
        if depth_m.shape != self._range.shape:
            raise SceneError(
                f'AtmosphereHook: depth image {depth_m.shape} does not match the rig '
                f'{self.rig.width}x{self.rig.height}')

    def _transmittance_rows(self, depth_m: np.ndarray, rows: slice) -> np.ndarray:
        """Transmittance of the rows ``rows`` into ``self._t[rows]`` (HxWx3 float32 view)."""
        rng, t = self._range[rows], self._t[rows]
        cv2.multiply(depth_m[rows], self._factor[rows], dst=rng)
        # exp(-30) ~ 1e-13 is black to 8 bits; deeper exponents give float denormals, which
        # make the following passes several times slower (dense dust at 100+ m).
        if self._grey:  # one exponent per pixel, then copied to the three channels
            cv2.multiply(rng, self._neg_beta[0], dst=rng)
            cv2.max(rng, MIN_EXPONENT, dst=rng)
            cv2.exp(rng, dst=rng)
            cv2.merge([rng, rng, rng], dst=t)
        else:
            cv2.merge([rng, rng, rng], dst=t)
            cv2.multiply(t, self._neg_beta, dst=t)
            cv2.max(t, (MIN_EXPONENT,) * 4, dst=t)
            cv2.exp(t, dst=t)
        return t

    def transmittance(self, depth_m: np.ndarray) -> np.ndarray:
        """Per-channel transmittance for a planar depth image: HxWx3 float32, internal buffer."""
        self._check(depth_m)
        for rows in self._strips:
            self._transmittance_rows(depth_m, rows)
        return self._t

    def apply(self, rgb: np.ndarray, depth_m: np.ndarray, camera: str) -> None:
        """Attenuate ``rgb`` (uint8 HxWx3, RGB) in place using planar ``depth_m`` (inf = sky).

        Rows that are sky from edge to edge (a quarter of a street view, more above hills)
        are set to the airlight directly: ``t = exp(-30)`` makes that their exact result.
        """
        del camera  # the same law for both cameras: only the depth differs
        self._check(depth_m)
        sky_rows = depth_m.min(axis=1) == np.inf  # numpy: 20x faster than cv2.reduce here
        for rows, sky in self._runs(sky_rows):
            out = rgb[rows]
            if sky:
                np.copyto(out, self._air_row)  # a (W, 3) row: 80x faster than a 3-vector
                continue
            t = self._transmittance_rows(depth_m, rows)
            diff = self._diff[rows]
            cv2.subtract(out, self._air, dst=diff, dtype=cv2.CV_32F)
            cv2.multiply(diff, t, dst=diff)
            cv2.add(diff, self._air, dst=diff)
            # |x| of a value in [0, 255], rounded half to even and saturated: what the old
            # cv2.add(..., dtype=CV_8U) did in one (three times slower) mixed-type pass.
            cv2.convertScaleAbs(diff, dst=out)

    def _runs(self, sky_rows: np.ndarray) -> list[tuple[slice, bool]]:
        """Row ranges of all-sky rows (whole runs) and of the others (at most STRIP_ROWS)."""
        edges = np.flatnonzero(np.diff(sky_rows.view(np.int8))) + 1
        bounds = [0, *edges.tolist(), sky_rows.size]
        runs = []
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if sky_rows[lo]:
                runs.append((slice(lo, hi), True))
                continue
            for start in range(lo, hi, self.STRIP_ROWS):
                runs.append((slice(start, min(start + self.STRIP_ROWS, hi)), False))
        return runs
