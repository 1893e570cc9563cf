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
#: Left out too: this module decides digests, not pixels, and it holds the table below, which
#: must be able to grow without changing the digest it is keyed by.
DIGEST_SOURCE = 'code_digest.py'
#: What the renderer imports from ``weather_model`` besides the model (digested by value).
RENDER_CONSTANTS = ('LEAF_COLOURS', 'DEFAULT_EXPOSURE_S')

#: Source digests of simulator code that renders byte for byte what an earlier digest
#: rendered -> that earlier digest, the one sequences, vocabularies and sweep rows carry.
#: Why: every byte of ``sim/*.py`` counts (a comment too), so a change that draws nothing
#: differently (an IPC fix in ``camera_workers.py``) made a ~9 h ORB-SLAM3 catalog stale.
#: An entry is a claim; it needs the evidence beside it (frames of every world and weather
#: compared byte for byte under both codes), and a change that moves any pixel gets none.
#: Values are never keys (no chains): the digest of a render stays the first one it had.
RENDER_EQUIVALENT: dict[str, str] = {
    # 2026-12-25: the sources of world 24965f6e, with this module left out of its own digest.
    '21fa5778b56fc2d2': '24965f6e60c80f87',
    # 2026-12-25: camera_workers ends a camera process on a broken pipe as on EOF (a killed
    # main process).  `generate` of all 36 ids, 3 frames at 800x600 in camera processes with
    # depth, under 24965f6e's code and this one: 540 of 540 files byte for byte the same.
    '4629583a970d54ba': '24965f6e60c80f87',
}


def source_digest() -> str:
    """16 hex digits over every ``sim/*.py`` but the weather table and this module."""
    root = _SIM_SOURCES.parent
    sha = hashlib.sha256()
    for path in sorted(_SIM_SOURCES.rglob('*.py')):
        if path.parent == _SIM_SOURCES and path.name in (WEATHER_TABLE_SOURCE, DIGEST_SOURCE):
            continue
        sha.update(str(path.relative_to(root)).encode())
        sha.update(path.read_bytes())
    return sha.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def world_code_digest() -> str:
    """The digest of what the simulator's code renders.

    That is :func:`source_digest`, or the earlier digest this code renders identically to
    (:data:`RENDER_EQUIVALENT`).
    """
    source = source_digest()
    return RENDER_EQUIVALENT.get(source, source)


def weather_code_digest(weather: WeatherParams) -> str:
    """16 hex digits over the physics ``weather`` is rendered with (the model's ``repr``).

    The dataclasses' ``repr`` lists every field with full float precision, so two weathers
    share a digest exactly when the renderer receives the same numbers for them.
    """
    model = _weather_model.weather_model(weather)
    constants = [(name, getattr(_weather_model, name)) for name in RENDER_CONSTANTS]
    return hashlib.sha256(repr((model, constants)).encode()).hexdigest()[:16]
