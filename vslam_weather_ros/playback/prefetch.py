"""Ordered read-ahead on worker threads, so decoding never delays a frame that is due.

A stereo 800x600 PNG pair takes ~10-20 ms to decode here, a third to a half of the 33 ms
budget at 1x.  ``cv2.imdecode`` (and the memcpy into messages) release the GIL, so a few
threads working ahead of the publisher keep it fed without the pickling cost of processes.
Results come back strictly in submission order; a worker's exception surfaces when its item is
reached, not earlier, so a corrupt frame 500 stops playback at frame 500 with its own message.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import Callable, Generic, Iterable, Iterator, TypeVar

from vslam_weather_ros.errors import ParameterError

ItemT = TypeVar('ItemT')
ResultT = TypeVar('ResultT')


class Prefetcher(Generic[ItemT, ResultT]):
    """Iterate ``(item, load(item))`` over ``items`` with up to ``ahead`` loads in flight.

    ``items`` may be endless (a looping schedule); only ``ahead`` results are ever held, which
    bounds memory (``ahead`` x a stereo frame).  Use as a context manager, or call
    :meth:`close`, so the workers stop when playback ends early.
    """

    def __init__(self, load: Callable[[ItemT], ResultT], items: Iterable[ItemT], *,
                 workers: int = 2, ahead: int = 8) -> None:
        if workers < 1:
            raise ParameterError(f'parameter workers: {workers} must be >= 1')
        if ahead < 1:
            raise ParameterError(f'parameter prefetch: {ahead} must be >= 1')
        self._load = load
        self._items = iter(items)
        self._ahead = ahead
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix='prefetch')
        self._pending: deque[tuple[ItemT, Future[ResultT]]] = deque()
        self._exhausted = False
        self._fill()

    def _fill(self) -> None:
        while not self._exhausted and len(self._pending) < self._ahead:
            try:
                item = next(self._items)
            except StopIteration:
                self._exhausted = True
                return
            self._pending.append((item, self._pool.submit(self._load, item)))

    def __iter__(self) -> Iterator[tuple[ItemT, ResultT]]:
        return self

    def __next__(self) -> tuple[ItemT, ResultT]:
        if not self._pending:
            raise StopIteration
        item, future = self._pending.popleft()
        try:
            result = future.result()
        except BaseException:
            self.close()
            raise
        self._fill()
        return item, result

    def wait_ready(self, count: int, timeout_s: float) -> int:
        """Block until the next ``count`` loads are done (or ``timeout_s``); returns how many are.

        The player calls this once before starting its clock (a pre-roll), so the first
        frames at 1x leave on time instead of waiting for a cold decoder.
        """
        head = [f for _, f in list(self._pending)[:max(0, count)]]
        wait(head, timeout=timeout_s)
        return sum(1 for f in head if f.done())

    @property
    def ready(self) -> int:
        """How many loads are finished and waiting (for diagnostics)."""
        return sum(1 for _, f in self._pending if f.done())

    def close(self) -> None:
        for _, future in self._pending:
            future.cancel()
        self._pending.clear()
        self._exhausted = True
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> Prefetcher[ItemT, ResultT]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
