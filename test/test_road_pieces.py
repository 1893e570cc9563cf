"""The road atlas deal: no 10 m road segment repeats another one soon (false loops, issue 9)."""

from __future__ import annotations

import itertools

import numpy as np

from vslam_weather_ros.sim.road_pieces import ORIENTATIONS, road_pieces, RoadPiece
from vslam_weather_ros.sim.world import ROAD_ATLAS_COLUMNS

VARIANTS = ROAD_ATLAS_COLUMNS ** 2


def _deal(count: int, seed: int = 7) -> list[RoadPiece]:
    return list(itertools.islice(road_pieces(np.random.default_rng(seed), VARIANTS), count))


def test_each_round_shows_every_texture_once() -> None:
    per_round = 2 * VARIANTS
    deal = _deal(3 * per_round)
    for k in range(3):
        textures = [(p.variant, p.half) for p in deal[k * per_round:(k + 1) * per_round]]
        assert sorted(textures) == [(v, h) for v in range(VARIANTS) for h in range(2)]
    assert deal[:per_round] != deal[per_round:2 * per_round]   # a new order each round


def test_a_piece_in_one_orientation_comes_back_only_after_every_orientation() -> None:
    span = ORIENTATIONS * 2 * VARIANTS
    deal = _deal(span + 1)
    assert len(set(deal[:span])) == span
    assert deal[span] in deal[:span]              # then the deal starts over
    orientations = {(p.mirror, p.reverse) for p in deal}
    assert orientations == set(itertools.product((False, True), repeat=2))


def test_the_deal_is_seeded() -> None:
    assert _deal(40, seed=1) == _deal(40, seed=1)
    assert _deal(40, seed=1) != _deal(40, seed=2)
