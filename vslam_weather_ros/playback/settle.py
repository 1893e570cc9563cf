"""When a consumer is done after the last frame: its output topic has gone quiet.

A fixed settle time after playback either wastes the CI job's time or cuts off a SLAM node
that is still working off its queue: through ``play_with_slam`` ORB-SLAM3 still had 25 of 300
pairs queued when the old fixed 3 s were over (2026-12-22, beside a sweep; 91 % coverage).  The
player instead watches the SLAM's output after its last frame and ends once nothing has arrived
for ``quiet_s`` (or ``timeout_s`` after the last frame at the latest).  A consumer that never
publishes is quiet from the last frame on.

Pure logic on monotonic nanoseconds, fed from the subscription's callback thread and read by
the playback thread (hence the lock), so the rule is unit-tested without DDS.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
from typing import Optional

from vslam_weather_ros.stamps import NS_PER_S


@dataclass(frozen=True)
class SettleVerdict:
    """Why the wait ended and what arrived meanwhile, for the player's log line."""

    reason: str            # 'quiet' or 'timeout'
    waited_s: float        # from the last frame
    messages: int          # arrived on the topic after the last frame


class QuietWatch:
    """Arrivals on one topic; :meth:`verdict` says when it has been quiet long enough."""

    def __init__(self, quiet_s: float, timeout_s: float) -> None:
        if not quiet_s > 0:
            raise ValueError(f'quiet_s must be > 0, got {quiet_s}')
        if not timeout_s >= 0:
            raise ValueError(f'timeout_s must be >= 0, got {timeout_s}')
        self.quiet_ns = int(quiet_s * NS_PER_S)
        self.timeout_ns = int(timeout_s * NS_PER_S)
        self._lock = threading.Lock()
        self._last_ns: Optional[int] = None      # last arrival (or the last frame)
        self._end_ns: Optional[int] = None       # the last frame went out
        self._after_end = 0
        self.total = 0

    def note(self, now_ns: int) -> None:
        """A message arrived (callback thread)."""
        with self._lock:
            self.total += 1
            self._last_ns = now_ns if self._last_ns is None else max(self._last_ns, now_ns)
            if self._end_ns is not None:
                self._after_end += 1

    def playback_ended(self, now_ns: int) -> None:
        """The last frame is out: quiet is counted from here or the last arrival after it."""
        with self._lock:
            self._end_ns = now_ns
            self._last_ns = now_ns if self._last_ns is None else max(self._last_ns, now_ns)

    def verdict(self, now_ns: int) -> Optional[SettleVerdict]:
        """None while the wait goes on; else why it ended."""
        with self._lock:
            if self._end_ns is None or self._last_ns is None:
                return None
            waited_ns = now_ns - self._end_ns
            if now_ns - self._last_ns >= self.quiet_ns:
                reason = 'quiet'
            elif waited_ns >= self.timeout_ns:
                reason = 'timeout'
            else:
                return None
            return SettleVerdict(reason, waited_ns / NS_PER_S, self._after_end)
