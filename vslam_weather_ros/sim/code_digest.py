"""A digest of the simulator's own sources: which renders can be compared.

Determinism holds for one install: the same id and seed give bit-identical frames only while
the world, texture and weather code is the same.  Anything derived from renders (a sequence on
disk, a trained vocabulary, a sweep row) carries this digest so that code which renders
differently is noticed instead of silently mixed in: on 2026-12-18 a sweep reused sequences
rendered before the road-snow change while the rows beside them came from after it.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

_SIM_SOURCES = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=1)
def world_code_digest() -> str:
    """16 hex digits over every ``sim/*.py`` (path and bytes): a comment change counts too."""
    root = _SIM_SOURCES.parent
    sha = hashlib.sha256()
    for path in sorted(_SIM_SOURCES.rglob('*.py')):
        sha.update(str(path.relative_to(root)).encode())
        sha.update(path.read_bytes())
    return sha.hexdigest()[:16]
