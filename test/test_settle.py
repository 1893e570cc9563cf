"""``playback.settle.QuietWatch``: when a consumer's output has gone quiet after playback."""

from __future__ import annotations

import pytest

from vslam_weather_ros.playback.settle import QuietWatch

S = 1_000_000_000


def test_nothing_ends_before_playback_has() -> None:
    watch = QuietWatch(quiet_s=1.0, timeout_s=5.0)
    watch.note(0)
    assert watch.verdict(100 * S) is None  # a consumer's pause mid-run ends nothing


def test_quiet_counts_from_the_last_message_after_the_end() -> None:
    watch = QuietWatch(quiet_s=1.0, timeout_s=60.0)
    watch.note(1 * S)
    watch.playback_ended(10 * S)
    for t in (10.5, 11.2, 11.9):  # still working off its queue
        watch.note(int(t * S))
    assert watch.verdict(int(12.8 * S)) is None
    verdict = watch.verdict(int(12.9 * S))
    assert verdict is not None and verdict.reason == 'quiet'
    assert verdict.messages == 3 and verdict.waited_s == pytest.approx(2.9)
    assert watch.total == 4


def test_a_consumer_that_never_publishes_is_quiet_from_the_last_frame() -> None:
    watch = QuietWatch(quiet_s=2.0, timeout_s=60.0)
    watch.playback_ended(5 * S)
    assert watch.verdict(int(6.9 * S)) is None
    verdict = watch.verdict(7 * S)
    assert verdict is not None and verdict.reason == 'quiet' and verdict.messages == 0


def test_a_consumer_that_never_stops_meets_the_timeout() -> None:
    watch = QuietWatch(quiet_s=1.0, timeout_s=3.0)
    watch.playback_ended(0)
    for k in range(1, 40):
        watch.note(k * S // 10)
        assert watch.verdict(k * S // 10) is None or k >= 30
    verdict = watch.verdict(3 * S + 1)
    assert verdict is not None and verdict.reason == 'timeout' and verdict.messages == 39


@pytest.mark.parametrize('quiet,timeout', [(0.0, 1.0), (-1.0, 1.0), (1.0, -0.5)])
def test_bad_limits_are_refused(quiet: float, timeout: float) -> None:
    with pytest.raises(ValueError):
        QuietWatch(quiet, timeout)
