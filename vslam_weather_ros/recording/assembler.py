"""Stereo frames from separate topics: pair left/right by identical stamp, add the pose.

Each topic arrives in order (DDS keeps per-writer order), but topics interleave freely.  A frame
is complete when its left image, right image and ground-truth pose with the *same* stamp are
all here.  When a newer frame completes, an older incomplete one can never complete any more
(its missing parts would have arrived first on their topics), so it is dropped with the reason;
frames therefore leave strictly in stamp order, which the native writer requires.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vslam_weather_ros.frames import Pose
from vslam_weather_ros.recording.stats import RecordingStats


@dataclass(frozen=True)
class StereoFrame:
    stamp_ns: int
    left_rgb: np.ndarray
    right_rgb: np.ndarray
    T_ned_body: Pose  # noqa: N815 - car pose, AirSim NED


@dataclass
class _Partial:
    left: np.ndarray | None = None
    right: np.ndarray | None = None
    pose: Pose | None = None

    def complete(self) -> bool:
        return self.left is not None and self.right is not None and self.pose is not None

    def missing(self) -> str:
        parts = [name for name, v in (('left image', self.left), ('right image', self.right),
                                      ('pose', self.pose)) if v is None]
        return ' and '.join(parts)


@dataclass
class StereoAssembler:
    """Collects parts by stamp; :meth:`add_*` return the frames they completed, oldest first.

    Args:
        stats: where drops are counted (reason prefix ``native: no ...``).
        max_pending: incomplete stamps kept at most (a stalled topic cannot grow memory).
    """

    stats: RecordingStats = field(default_factory=RecordingStats)
    max_pending: int = 64
    _parts: dict[int, _Partial] = field(default_factory=dict)
    _last_out: int | None = None

    def add_image(self, camera: str, stamp_ns: int, rgb: np.ndarray) -> list[StereoFrame]:
        part = self._part(stamp_ns, f'{camera} image')
        if part is None:
            return []
        if camera == 'left':
            part.left = rgb
        else:
            part.right = rgb
        return self._emit(stamp_ns)

    def add_pose(self, stamp_ns: int, T_ned_body: Pose) -> list[StereoFrame]:  # noqa: N803
        part = self._part(stamp_ns, 'pose')
        if part is None:
            return []
        part.pose = T_ned_body
        return self._emit(stamp_ns)

    def finish(self) -> None:
        """Count what never completed (end of recording)."""
        for part in self._parts.values():
            self.stats.drop(f'native: incomplete frame (no {part.missing()})')
        self._parts.clear()

    def _part(self, stamp_ns: int, what: str) -> _Partial | None:
        stamp_ns = int(stamp_ns)
        if self._last_out is not None and stamp_ns <= self._last_out:
            self.stats.drop(f'native: late or repeated {what}')
            return None
        part = self._parts.get(stamp_ns)
        if part is None:
            part = self._parts[stamp_ns] = _Partial()
            if len(self._parts) > self.max_pending:
                oldest = min(self._parts)
                self.stats.drop(
                    f'native: incomplete frame (no {self._parts.pop(oldest).missing()})')
        return part

    def _emit(self, stamp_ns: int) -> list[StereoFrame]:
        part = self._parts.get(int(stamp_ns))
        if part is None or not part.complete():
            return []
        for older in sorted(s for s in self._parts if s < stamp_ns):
            self.stats.drop(f'native: incomplete frame (no {self._parts.pop(older).missing()})')
        del self._parts[stamp_ns]
        self._last_out = stamp_ns
        assert part.left is not None and part.right is not None and part.pose is not None
        return [StereoFrame(stamp_ns, part.left, part.right, part.pose)]
