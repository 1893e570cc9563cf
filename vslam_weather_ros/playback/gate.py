"""When ``--wait-for-subscribers N`` lets playback start: enough matches, then no change.

Why a settle window and not just a count: DDS discovery is two-sided and per endpoint.  A
subscriber node's subscriptions are announced one by one, so the player may see the left image
subscription matched while the right one is still unknown; and a publisher sees a subscription
slightly *before* that subscription has matched the publisher, while a reader drops samples of
writers it does not know yet.  Starting at the first moment the counts look right therefore lost
the first frames on the topic matched last (a stereo consumer got its first frames with one
camera only).  The gate opens when every topic that has a subscription has at least ``wanted``
of them *and* no count has changed for ``settle_ns``: an endpoint that appears during the window
restarts it, and the window also gives the subscribers' side time to match us.

Topics nobody subscribes to do not hold playback: a VO does not take odometry, a mono consumer
takes one camera.  Pure logic on counts and a monotonic clock, so it is tested exactly.
"""

from __future__ import annotations

from typing import Optional, Sequence

#: Default quiet time after the last change of the subscription counts.
SETTLE_NS = 500_000_000


class SubscriberGate:
    """Feed it the per-topic subscription counts; :meth:`update` says when playback may start."""

    def __init__(self, wanted: int, settle_ns: int = SETTLE_NS) -> None:
        self.wanted = wanted
        self.settle_ns = settle_ns
        self._counts: Optional[tuple[int, ...]] = None
        self._since_ns = 0

    @staticmethod
    def satisfied(counts: Sequence[int], wanted: int) -> bool:
        """Some topic is subscribed and every subscribed topic has ``wanted`` subscriptions."""
        return any(counts) and all(c >= wanted for c in counts if c)

    def update(self, counts: Sequence[int], now_ns: int) -> bool:
        """True once the counts are satisfied and unchanged for ``settle_ns`` up to ``now_ns``."""
        if self.wanted <= 0:
            return True
        counts = tuple(int(c) for c in counts)
        if counts != self._counts:
            self._counts, self._since_ns = counts, now_ns
        return self.satisfied(counts, self.wanted) and now_ns - self._since_ns >= self.settle_ns

    def describe(self, topics: Sequence[str]) -> str:
        """The last counts per topic, for the log line while waiting."""
        counts = self._counts or (0,) * len(topics)
        return ', '.join(f'{t} {c}' for t, c in zip(topics, counts))
