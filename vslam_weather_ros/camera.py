"""The stereo rig: intrinsics and mounting, one definition for sim, formats and ROS messages.

The paper's rig is two identical undistorted 800x600 cameras with a 90 deg horizontal field of
view, 0.52 m apart, 1.9 m above the car origin.  Everything that needs fx, the baseline or the
mount reads it from :class:`StereoRig` so a resolution change cannot leave one consumer behind.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
import math
from typing import Any, Mapping

import numpy as np

from vslam_weather_ros.errors import ParameterError


@dataclass(frozen=True)
class StereoRig:
    """Pinhole stereo pair, rectified (R = I, D = 0), left camera is the reference.

    Mount offsets are in the car's body frame with AirSim/NED axes (x forward, y right,
    z down), as in the paper: left camera at (0, -baseline/2, -height).
    """

    width: int = 800
    height: int = 600
    fx: float = 400.0
    fy: float = 400.0
    cx: float = 400.0
    cy: float = 300.0
    baseline_m: float = 0.52
    mount_height_m: float = 1.9
    mount_forward_m: float = 0.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ParameterError(
                f'camera resolution {self.width}x{self.height} is too small (min 16x16)')
        if self.fx <= 0 or self.fy <= 0:
            raise ParameterError(f'camera focal length fx={self.fx}, fy={self.fy} must be > 0')
        if self.baseline_m <= 0:
            raise ParameterError(f'stereo baseline {self.baseline_m} m must be > 0')

    @classmethod
    def paper(cls, width: int = 800, height: int = 600) -> StereoRig:
        """The paper's rig rendered at another resolution: 90 deg horizontal FOV, square pixels.

        MuJoCo renders square pixels from the camera's ``fovy`` alone, so at an aspect other
        than 4:3 an anisotropic :meth:`scaled` (fx != fy) would describe images MuJoCo never
        draws; here fx = fy = width / 2 and the vertical field of view follows the height.
        """
        focal = cls.fx * width / cls.width
        return replace(cls(), width=int(width), height=int(height), fx=focal, fy=focal,
                       cx=cls.cx * width / cls.width, cy=cls.cy * height / cls.height)

    def scaled(self, width: int, height: int) -> StereoRig:
        """Same field of view at another resolution: fx, fy, cx, cy scale with the image."""
        sx = width / self.width
        sy = height / self.height
        return replace(self, width=int(width), height=int(height), fx=self.fx * sx,
                       fy=self.fy * sy, cx=self.cx * sx, cy=self.cy * sy)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view, what MuJoCo's ``<camera fovy>`` takes."""
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def fovx_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name of the matrix
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def P(self, camera: str) -> np.ndarray:  # noqa: N802
        """3x4 projection of the rectified pair; the right camera carries Tx = -fx * B."""
        tx = 0.0 if camera == 'left' else -self.fx * self.baseline_m
        return np.array([[self.fx, 0.0, self.cx, tx], [0.0, self.fy, self.cy, 0.0],
                         [0.0, 0.0, 1.0, 0.0]])

    def disparity_px(self, depth_m: np.ndarray | float) -> np.ndarray | float:
        """Disparity of a point at planar depth z: fx * B / z."""
        return self.fx * self.baseline_m / depth_m

    def mount_ned(self, camera: str) -> np.ndarray:
        """Camera position in the car body frame, NED axes (AirSim's vehicle settings)."""
        side = -0.5 if camera == 'left' else 0.5
        return np.array([self.mount_forward_m, side * self.baseline_m, -self.mount_height_m])

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> StereoRig:
        known = {k: values[k] for k in cls.__dataclass_fields__ if k in values}
        try:
            return cls(**known)
        except TypeError as err:
            raise ParameterError(f'bad camera description {dict(values)!r}: {err}') from err


CAMERAS: tuple[str, str] = ('left', 'right')
