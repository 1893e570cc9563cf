"""Stereo pairs from two independently delivered image topics, and a bounded hand-off queue.

The left and right topics arrive as separate DDS streams: either half of a pair may come first,
and the other half of an *older* pair may still be queued.  :class:`StereoPairer` pairs by
identical stamp, emits pairs in stamp order and counts what never paired.  :class:`PairQueue`
hands pairs from the executor's callbacks to a worker thread that runs a slow tracker, so the
callbacks return at once (a blocked callback lets the DDS history overflow, which loses frames
silently); when the tracker falls behind for longer than the queue covers, the oldest pair is
dropped and counted, never silently.
"""

from __future__ import annotations

from collections import deque
import threading
from typing import Any, Generic, Optional, TypeVar

T = TypeVar('T')


class StereoPairer:
    """Pairs ``(camera, stamp, msg)`` by stamp; at most ``max_pending`` halves wait per camera."""

    def __init__(self, max_pending: int) -> None:
        self.max_pending = max_pending
        self._pending: dict[str, dict[int, Any]] = {'left': {}, 'right': {}}
        self._last: Optional[int] = None
        self.unpaired = 0  # halves whose partner never came (trimmed)
        self.late = 0  # pairs completed after a newer one was emitted

    @property
    def waiting(self) -> int:
        """Halves still waiting for their partner (at the end: never paired)."""
        return sum(len(side) for side in self._pending.values())

    def add(self, camera: str, stamp_ns: int, msg: Any) -> Optional[tuple[int, Any, Any]]:
        """The completed ``(stamp, left, right)``, or None (waiting, or too late)."""
        self._pending[camera][stamp_ns] = msg
        other = self._pending['right' if camera == 'left' else 'left']
        if stamp_ns not in other:
            for side in self._pending.values():
                while len(side) > self.max_pending:
                    del side[min(side)]
                    self.unpaired += 1
            return None
        left = self._pending['left'].pop(stamp_ns)
        right = self._pending['right'].pop(stamp_ns)
        if self._last is not None and stamp_ns <= self._last:
            self.late += 1
            return None
        self._last = stamp_ns
        return stamp_ns, left, right


class PairQueue(Generic[T]):
    """A bounded FIFO between threads that drops (and counts) the oldest item when full."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: deque[T] = deque()
        self._cond = threading.Condition()
        self.dropped = 0

    def put(self, item: T) -> Optional[T]:
        """Queue ``item``; returns the oldest item dropped to make room, if any."""
        with self._cond:
            dropped = None
            if len(self._items) >= self.size:
                dropped = self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify_all()
            return dropped

    def get(self, timeout_s: float) -> Optional[T]:
        """The oldest item, waiting up to ``timeout_s``; None if there is none (or on wake)."""
        with self._cond:
            if not self._items:
                self._cond.wait(timeout_s)
            return self._items.popleft() if self._items else None

    def wait(self, timeout_s: float) -> None:
        """Sleep until something is queued, :meth:`wake` is called, or ``timeout_s``."""
        with self._cond:
            self._cond.wait(timeout_s)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def clear(self) -> None:
        with self._cond:
            self._items.clear()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class TransportGaps:
    """Messages a publisher sent that never arrived, from the DDS publication sequence numbers.

    A reliable stream still loses samples when the publisher's history (keep-last ``depth``)
    moves on before a slow or starved reader acknowledged them; nothing but the sequence numbers
    (rclpy's ``MessageInfo``) shows it.  Per topic; a number that goes back (another publisher,
    a restart) starts over.  RMWs that report no numbers (0) are not counted.
    """

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self.lost = 0

    def seen(self, topic: str, sequence_number: int) -> int:
        """Record one arrival; returns how many were missing just before it."""
        if not sequence_number:
            return 0
        last = self._last.get(topic)
        self._last[topic] = sequence_number
        if last is None or sequence_number <= last:
            return 0
        missing = sequence_number - last - 1
        self.lost += missing
        return missing
