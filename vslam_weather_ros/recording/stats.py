"""What a recording received, wrote and dropped, and why: the numbers the summary reports."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import threading


@dataclass
class RecordingStats:
    """Counters kept by the recorder; ``summary()`` is the one line logged at the end.

    ``arrived`` counts messages per topic as delivered, ``written`` messages per topic in the
    bag, ``frames_written`` stereo frames in the native folder; ``dropped`` maps a reason
    (e.g. ``'native: no right image'``) to a count.
    """

    arrived: Counter[str] = field(default_factory=Counter)
    written: Counter[str] = field(default_factory=Counter)
    frames_written: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def drop(self, reason: str, count: int = 1) -> None:
        """Count a drop; safe from the executor and the native thread at once."""
        if count:
            with self._lock:
                self.dropped[reason] += count

    @property
    def arrived_total(self) -> int:
        return sum(self.arrived.values())

    @property
    def written_total(self) -> int:
        return sum(self.written.values())

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def summary(self) -> str:
        drops = ', '.join(f'{n} {why}' for why, n in sorted(self.dropped.items())) or 'none'
        per_topic = ', '.join(f'{t}={n}' for t, n in sorted(self.arrived.items())) or 'none'
        return (f'arrived {self.arrived_total} messages ({per_topic}); bag messages written '
                f'{self.written_total}; native frames written {self.frames_written}; '
                f'dropped {self.dropped_total} ({drops})')

    def as_dict(self) -> dict[str, object]:
        return {'arrived': dict(self.arrived), 'written': dict(self.written),
                'frames_written': self.frames_written, 'dropped': dict(self.dropped)}
