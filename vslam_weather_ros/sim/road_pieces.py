"""Which piece of the road atlas each 10 m road segment shows, dealt so that none repeats soon.

The suburb's road is drawn in 10 m segments, each showing one half of one atlas variant,
mirrored across and/or reversed along the road or not.  Drawn at random with replacement,
32 of the route's 80 segments repeated an earlier one exactly, and in fog ORB-SLAM3 closed a
false loop between two identical segments 40 m apart (the near road was all it still saw).
Here the pieces are *dealt* like cards instead.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
import itertools

import numpy as np

#: Orientations a piece can be laid in: (mirror, reverse) as two bits.
ORIENTATIONS = 4


@dataclass(frozen=True)
class RoadPiece:
    """One 10 m segment's texture: atlas ``variant``, its ``half`` (0/1), and orientation."""

    variant: int
    half: int
    mirror: bool
    reverse: bool


def road_pieces(rng: np.random.Generator, variants: int) -> Iterator[RoadPiece]:
    """An endless deal of road pieces: every (variant, half) once per round, in a new order.

    A piece's orientation advances by one per round from a random start, so the same piece
    in the same orientation comes back only after :data:`ORIENTATIONS` rounds, i.e. after
    ``4 * 2 * variants`` segments (128 with a 4 x 4 atlas: more than a whole route), and
    within a round no two segments share a texture at all.
    """
    pieces = [(variant, half) for variant in range(variants) for half in range(2)]
    start = rng.integers(ORIENTATIONS, size=len(pieces))
    for round_index in itertools.count():
        for i in rng.permutation(len(pieces)):
            turn = int(start[i] + round_index) % ORIENTATIONS
            variant, half = pieces[i]
            yield RoadPiece(variant, half, mirror=bool(turn & 1), reverse=bool(turn & 2))
