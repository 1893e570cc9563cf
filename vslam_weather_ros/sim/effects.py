"""One entry point from weather parameters to the renderer's hooks (the Simulator calls it).

``build_hooks(model, rig, weather, seed)`` derives the physical model of the weather
(:mod:`weather_model`), sets the model's lights for it (:mod:`lighting`), and returns the scene
hooks (3-D particles, :mod:`particles`) and image hooks (fog/dust/haze, :mod:`atmosphere`) for
:class:`~vslam_weather_ros.sim.render.StereoRenderer`.  Road cover is not a hook: it is baked
into the road texture when the world is built (:mod:`road_cover`, via ``world._road_texture``).
Clear weather returns no hooks at all, so it costs nothing.
"""

from __future__ import annotations

import math
import weakref

import mujoco

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.sim.atmosphere import AtmosphereHook
from vslam_weather_ros.sim.lighting import apply_lighting
from vslam_weather_ros.sim.particles import ParticleHook
from vslam_weather_ros.sim.render import add_stereo_cameras, StereoFrameBuffers, StereoRenderer
from vslam_weather_ros.sim.weather_model import DEFAULT_EXPOSURE_S, weather_model
from vslam_weather_ros.sim.world import build_world
from vslam_weather_ros.weather import WeatherParams

#: Light colours of each model before any weather touched them (runtime weather changes).
_BASE_LIGHTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def build_hooks(model: mujoco.MjModel, rig: StereoRig, weather: WeatherParams, seed: int, *,
                exposure_s: float = DEFAULT_EXPOSURE_S) -> tuple[list, list]:
    """Scene and image hooks for ``weather``; also sets ``model``'s lights (in place).

    Calling it again on the same model with another weather (the sim node's runtime change)
    starts from the captured clear-weather lights, so effects never compound.
    """
    physical = weather_model(weather, exposure_s=exposure_s)
    base = _BASE_LIGHTS.get(model)
    _BASE_LIGHTS[model] = apply_lighting(model, physical.lighting, base)
    scene_hooks: list = []
    image_hooks: list = []
    if physical.particles:
        scene_hooks.append(ParticleHook(physical.particles, seed=seed,
                                        fovx_deg=rig.fovx_deg, fovy_deg=rig.fovy_deg,
                                        fx_px=rig.fx))
    if physical.atmosphere.active:
        image_hooks.append(AtmosphereHook(physical.atmosphere, rig))
    return scene_hooks, image_hooks


class WeatherPreview:
    """A world with the stereo rig parked at one pose, rendered with a weather's hooks.

    What the gallery, the benchmark and the rendering tests need: the real world, renderer and
    hooks, without driving the car (a mocap body holds the cameras, so any pose is one call).

    Args:
        world: ``urban`` or ``terrain``.
        weather: the weather (road cover is baked into the world, lights and hooks applied).
        seed: world and particle seed.
        rig: resolution/intrinsics.
        position_flu: rig body origin (x, y) in the MuJoCo world (FLU), on the ground.
        yaw_rad: heading (0 = along +x, the first leg of the route).
        hooks: False renders the same world without the weather's hooks (for overhead ratios).
    """

    def __init__(self, world: str, weather: WeatherParams, *, seed: int = 0,
                 rig: StereoRig | None = None, position_flu: tuple[float, float] = (20.0, 0.0),
                 yaw_rad: float = 0.0, hooks: bool = True) -> None:
        self.rig = rig or StereoRig()
        built = build_world(world, seed=seed, weather=weather, width=self.rig.width,
                            height=self.rig.height)
        self.world = built
        x, y = position_flu
        z = built.ground_height(x, -y)  # ground_height takes NED (x, y)
        body = built.spec.worldbody.add_body(
            name='weather_preview_rig', pos=[x, y, z], mocap=True,
            quat=[math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)])
        add_stereo_cameras(body, self.rig)
        self.model = built.spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        scene_hooks, image_hooks = (build_hooks(self.model, self.rig, weather, seed)
                                    if hooks else ([], []))
        self.scene_hooks = scene_hooks
        self.image_hooks = image_hooks
        self.renderer = StereoRenderer(self.model, self.rig, scene_hooks=scene_hooks,
                                       image_hooks=image_hooks)

    def move(self, position: tuple[float, float, float], yaw_rad: float) -> None:
        """Put the rig body at ``position`` (FLU, ground level) with heading ``yaw_rad``."""
        mocap = int(self.model.body('weather_preview_rig').mocapid[0])
        self.data.mocap_pos[mocap] = position
        self.data.mocap_quat[mocap] = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
        mujoco.mj_forward(self.model, self.data)

    def render(self, time_s: float = 0.0) -> StereoFrameBuffers:
        """Render both cameras at simulated time ``time_s``; returns StereoFrameBuffers."""
        self.data.time = time_s
        return self.renderer.render(self.data)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> WeatherPreview:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
