"""Digests of what decides a render: the simulator's code, and one weather's physics.

Determinism holds for one install: the same id and seed give bit-identical frames only while
the world, texture and weather code is the same.  Anything derived from renders (a sequence on
disk, a trained vocabulary, a sweep row) carries these digests so that code which renders
differently is noticed instead of silently mixed in: on 2026-12-18 a sweep reused sequences
rendered before the road-snow change while the rows beside them came from after it.

Why two digests: the level -> physics table (``weather_model.py``: visibility per fog level,
particle counts...) is what calibration against the paper changes, one family at a time, and
a whole-route ORB-SLAM3 row costs ~20 min.  Covered by the code digest, retuning fog 50 %
would invalidate every row of the catalog, clear weather included, although no pixel of those
changed.  So the code digest leaves ``weather_model.py`` out and each sequence also carries
the digest of *its own* physical weather (:func:`weather_code_digest`): what that module hands
the renderer for its weather, by value.  A change of the table changes exactly the digests of
the weathers whose physics it changes.  That is exact only while the renderer takes nothing
from ``weather_model`` but those values: ``test_code_digest`` checks every import from it.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from vslam_weather_ros.sim import weather_model as _weather_model
from vslam_weather_ros.weather import WeatherParams

_SIM_SOURCES = Path(__file__).resolve().parent
#: Left out of the code digest: its effect on a render is all in :func:`weather_code_digest`.
WEATHER_TABLE_SOURCE = 'weather_model.py'
#: What the renderer imports from ``weather_model`` besides the model (digested by value).
RENDER_CONSTANTS = ('LEAF_COLOURS', 'DEFAULT_EXPOSURE_S')


@functools.lru_cache(maxsize=1)
def world_code_digest() -> str:
    """16 hex digits over every ``sim/*.py`` but the weather table (path and bytes)."""
    root = _SIM_SOURCES.parent
    sha = hashlib.sha256()
    for path in sorted(_SIM_SOURCES.rglob('*.py')):
        if path.parent == _SIM_SOURCES and path.name == WEATHER_TABLE_SOURCE:
            continue
        sha.update(str(path.relative_to(root)).encode())
        sha.update(path.read_bytes())
    return sha.hexdigest()[:16]


def weather_code_digest(weather: WeatherParams) -> str:
    """16 hex digits over the physics ``weather`` is rendered with (the model's ``repr``).

    The dataclasses' ``repr`` lists every field with full float precision, so two weathers
    share a digest exactly when the renderer receives the same numbers for them.
    """
    model = _weather_model.weather_model(weather)
    constants = [(name, getattr(_weather_model, name)) for name in RENDER_CONSTANTS]
    return hashlib.sha256(repr((model, constants)).encode()).hexdigest()[:16]
