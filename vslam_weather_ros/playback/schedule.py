"""When each frame leaves, and with which stamp: the recorded schedule scaled by the rate.

Pure timing, no ROS and no I/O, so it is tested exactly.  The recorded stamps are the truth
(captures are not exactly 30 ms apart), so a frame's wall-clock offset from the start of playback
is ``(stamp - first_stamp) / rate``.  ``--loop`` replays the window again and again; each lap's
stamps are shifted by the lap length (window span + one median frame step), so stamps and
``/clock`` keep increasing: SLAM front ends and TF buffers treat time going backwards as a reset.

:class:`Pacer` maps offsets to deadlines on a monotonic clock and absorbs pauses and steps;
:class:`LatenessStats` summarises how late frames actually left.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Iterator, Sequence

import numpy as np

from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.stamps import NS_PER_S


@dataclass(frozen=True)
class PlaybackOptions:
    """What the user chooses about timing (CLI flags and ROS parameters of the player).

    Attributes:
        rate: speed factor on the recorded schedule; 0 means as fast as possible.
        loop: replay the window forever.
        start_s: skip this much recorded time from the first frame.
        duration_s: play this much recorded time (0: to the end); half-open window.
        restamp: stamp messages with the wall clock at publication instead of the recording.
    """

    rate: float = 1.0
    loop: bool = False
    start_s: float = 0.0
    duration_s: float = 0.0
    restamp: bool = False

    def __post_init__(self) -> None:
        for name, value in (('rate', self.rate), ('start', self.start_s),
                            ('duration', self.duration_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ParameterError(f'parameter {name}: {value!r} must be a finite number >= 0'
                                     + (' (0 = as fast as possible)' if name == 'rate' else ''))

    @property
    def unlimited(self) -> bool:
        return self.rate == 0


@dataclass(frozen=True)
class Slot:
    """One scheduled publication of a frame.

    Attributes:
        index: frame index in the source.
        lap: loop iteration (0 for the first pass).
        offset_ns: wall-clock time after the start of playback at which it is due.
        stamp_ns: the stamp it carries (recorded, shifted by whole laps when looping).
    """

    index: int
    lap: int
    offset_ns: int
    stamp_ns: int


class Schedule:
    """The frames of a window ``[start, start + duration)`` of recorded time, paced by a rate."""

    def __init__(self, stamps_ns: Sequence[int], options: PlaybackOptions = PlaybackOptions()
                 ) -> None:
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        if stamps.ndim != 1 or stamps.size == 0:
            raise ParameterError('cannot schedule a sequence without frames')
        if np.any(np.diff(stamps) <= 0):
            raise ParameterError('frame stamps must increase strictly')
        self.options = options
        self._stamps = stamps
        rel = stamps - stamps[0]
        begin_ns = round(options.start_s * NS_PER_S)
        first = int(np.searchsorted(rel, begin_ns, side='left'))
        if options.duration_s > 0:
            last = int(np.searchsorted(rel, begin_ns + round(options.duration_s * NS_PER_S),
                                       side='left'))
        else:
            last = stamps.size
        if first >= last:
            span_s = rel[-1] / NS_PER_S
            raise ParameterError(
                f'parameters start={options.start_s} s, duration={options.duration_s} s select '
                f'no frame; the sequence spans {span_s:.3f} s ({stamps.size} frames)')
        self.first, self.stop = first, last
        window = stamps[first:last]
        steps = np.diff(stamps)
        self.frame_step_ns = int(np.median(steps)) if steps.size else NS_PER_S // 30
        #: recorded length of one lap: window span plus one frame step
        self.lap_ns = int(window[-1] - window[0]) + self.frame_step_ns

    @property
    def indices(self) -> range:
        return range(self.first, self.stop)

    def __len__(self) -> int:
        """Frames per lap."""
        return self.stop - self.first

    @property
    def duration_ns(self) -> int:
        """Wall-clock length of one lap at the chosen rate (0 when unlimited)."""
        return 0 if self.options.unlimited else round(self.lap_ns / self.options.rate)

    def slot(self, index: int, lap: int = 0) -> Slot:
        if not self.first <= index < self.stop:
            raise ParameterError(f'frame {index} is outside the window {self.first}..'
                                 f'{self.stop - 1}')
        rec_offset = int(self._stamps[index] - self._stamps[self.first]) + lap * self.lap_ns
        offset = 0 if self.options.unlimited else round(rec_offset / self.options.rate)
        return Slot(index, lap, offset, int(self._stamps[index]) + lap * self.lap_ns)

    def __iter__(self) -> Iterator[Slot]:
        """Every slot in order; endless with ``loop``."""
        lap = 0
        while True:
            for index in self.indices:
                yield self.slot(index, lap)
            if not self.options.loop:
                return
            lap += 1


class Pacer:
    """Deadlines on a monotonic clock for slot offsets, with pause, resume and step.

    ``base_ns`` is the monotonic time at which offset 0 is due.  Pausing freezes the schedule:
    resuming moves the base by the paused time, so the next frame keeps its spacing to the one
    before instead of bursting out to catch up.  A step publishes one frame now and re-bases on
    it, so resuming after steps continues from there.
    """

    def __init__(self, now_ns: int, *, paused: bool = False) -> None:
        self.base_ns = now_ns
        self._paused_at: int | None = now_ns if paused else None

    @property
    def paused(self) -> bool:
        return self._paused_at is not None

    def deadline_ns(self, slot: Slot) -> int:
        return self.base_ns + slot.offset_ns

    def pause(self, now_ns: int) -> bool:
        """Returns False if already paused."""
        if self._paused_at is not None:
            return False
        self._paused_at = now_ns
        return True

    def resume(self, now_ns: int) -> bool:
        """Returns False if not paused."""
        if self._paused_at is None:
            return False
        self.base_ns += now_ns - self._paused_at
        self._paused_at = None
        return True

    def stepped(self, slot: Slot, now_ns: int) -> None:
        """``slot`` was just published on request while paused: it is 'on time' now."""
        self.base_ns = now_ns - slot.offset_ns
        if self._paused_at is not None:
            self._paused_at = now_ns

    def rebase(self, slot: Slot, now_ns: int) -> None:
        """Make ``slot`` due now (first frame after waiting for subscribers)."""
        self.base_ns = now_ns - slot.offset_ns
        if self._paused_at is not None:
            self._paused_at = now_ns


@dataclass(frozen=True)
class LatenessSummary:
    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    def __str__(self) -> str:
        if not self.count:
            return 'no paced frames'
        return (f'late vs schedule p50 {self.p50_ms:.2f} ms, p99 {self.p99_ms:.2f} ms, '
                f'max {self.max_ms:.2f} ms')


class LatenessStats:
    """How late each frame left relative to its deadline (never negative: early is 0)."""

    def __init__(self) -> None:
        self._late_ns: list[int] = []

    def add(self, late_ns: int) -> None:
        self._late_ns.append(max(0, int(late_ns)))

    def __len__(self) -> int:
        return len(self._late_ns)

    def summary(self) -> LatenessSummary:
        if not self._late_ns:
            return LatenessSummary(0, 0.0, 0.0, 0.0)
        late_ms = np.asarray(self._late_ns, dtype=np.float64) / 1e6
        p50, p99 = np.percentile(late_ms, [50, 99])
        return LatenessSummary(late_ms.size, float(p50), float(p99), float(late_ms.max()))
