"""Stamps stay exact integers through every reader and text form (stamps.py)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from vslam_weather_ros.stamps import (
    ns_to_seconds_text, seconds_text_to_ns, split_ns, stamp_to_ns)

#: An epoch stamp where a float second is off by hundreds of nanoseconds.
EPOCH_NS = 1_766_000_000_123_456_789


def test_epoch_stamp_round_trips_through_time_fields_and_text() -> None:
    sec, nanosec = split_ns(EPOCH_NS)
    assert (sec, nanosec) == (1_766_000_000, 123_456_789)
    assert stamp_to_ns(SimpleNamespace(sec=sec, nanosec=nanosec)) == EPOCH_NS
    text = ns_to_seconds_text(EPOCH_NS)
    assert text == '1766000000.123456789'
    assert seconds_text_to_ns(text) == EPOCH_NS
    assert int(float(text) * 1e9) != EPOCH_NS  # why none of this goes through float


@pytest.mark.parametrize(('text', 'ns'), [
    ('12', 12_000_000_000), ('12.5', 12_500_000_000), ('.000000001', 1),
    ('-1.25', -1_250_000_000), ('+3.000000000', 3_000_000_000),
    ('1.0000000005', 1_000_000_001), ('1.0000000004', 1_000_000_000),  # the 10th digit rounds
    ('1.5e3', 1_500_000_000_000), (' 7.000000002 ', 7_000_000_002),
])
def test_seconds_text_forms(text: str, ns: int) -> None:
    assert seconds_text_to_ns(text) == ns


@pytest.mark.parametrize('text', ['', 'abc', '1.2.3', '1.x', 'nan', 'inf', '-'])
def test_seconds_text_rejects_what_is_not_a_stamp(text: str) -> None:
    with pytest.raises(ValueError):
        seconds_text_to_ns(text)


def test_negative_text_keeps_its_sign_in_every_digit() -> None:
    assert ns_to_seconds_text(-1_250_000_000) == '-1.250000000'
    assert seconds_text_to_ns(ns_to_seconds_text(-1)) == -1
