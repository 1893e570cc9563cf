"""Weather lighting: dim, tint and diffuse the compiled model's lights in place.

Lights live in the compiled model (``light_diffuse``, ``light_ambient``, ``light_specular`` and
the headlight), which ``mjv_updateScene`` copies into the scene for *every* camera, so changing
them there keeps the two cameras in agreement by construction.  The original values are captured
once and every application starts from them, so switching weather at run time never compounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vslam_weather_ros.sim.weather_model import Lighting


@dataclass(frozen=True)
class LightState:
    """The clear-weather light colours of a model (copies, float64)."""

    diffuse: np.ndarray
    ambient: np.ndarray
    specular: np.ndarray
    head_diffuse: np.ndarray
    head_ambient: np.ndarray
    head_specular: np.ndarray

    @classmethod
    def capture(cls, model: mujoco.MjModel) -> LightState:
        head = model.vis.headlight
        return cls(np.array(model.light_diffuse), np.array(model.light_ambient),
                   np.array(model.light_specular), np.array(head.diffuse),
                   np.array(head.ambient), np.array(head.specular))


def apply_lighting(model: mujoco.MjModel, lighting: Lighting,
                   base: LightState | None = None) -> LightState:
    """Set the model's lights to ``base`` scaled by ``lighting``; returns ``base`` for reuse.

    Sun (diffuse, specular) is scaled by ``sun_scale``, ambient by ``ambient_scale``; both are
    tinted.  Values are clipped to [0, 1] like MuJoCo's own colour inputs.
    """
    base = base or LightState.capture(model)
    tint = np.asarray(lighting.tint_rgb)
    sun = lighting.sun_scale
    amb = lighting.ambient_scale
    model.light_diffuse[:] = np.clip(base.diffuse * sun * tint, 0.0, 1.0)
    model.light_specular[:] = np.clip(base.specular * sun, 0.0, 1.0)
    model.light_ambient[:] = np.clip(base.ambient * amb * tint, 0.0, 1.0)
    head = model.vis.headlight
    head.diffuse[:] = np.clip(base.head_diffuse * sun * tint, 0.0, 1.0)
    head.specular[:] = np.clip(base.head_specular * sun, 0.0, 1.0)
    head.ambient[:] = np.clip(base.head_ambient * amb * tint, 0.0, 1.0)
    return base
