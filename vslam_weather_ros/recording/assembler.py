"""Stereo frames from separate topics: pair left/right by identical stamp, add the pose.

Each topic arrives in order (DDS keeps per-writer order), but topics interleave freely and
run ahead of each other: small odometry messages can be hundreds of frames ahead of images
waiting in a busy recorder's queue, and the other way round: a pose lost in transport and
repaired by DDS reliability arrives up to a heartbeat period (seconds) late.  So poses are
kept apart (cheap, up to ``max_poses``) and images wait in partial frames bounded by bytes
(``max_pending_bytes``), not by a small count.  A frame is complete when its
left image, right image and ground-truth pose with the *same* stamp are all here.  When a newer
frame completes, an older incomplete one can never complete any more (its missing parts would
have arrived first on their topics), so it is dropped with the reason; frames therefore leave
strictly in stamp order, which the native writer requires.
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

    def missing(self, has_pose: bool) -> str:
        parts = [name for name, v in (('left image', self.left), ('right image', self.right))
                 if v is None] + ([] if has_pose else ['pose'])
        return ' and '.join(parts)


@dataclass
class StereoAssembler:
    """Collects parts by stamp; :meth:`add_*` return the frames they completed, oldest first.

    Args:
        stats: where drops are counted (reason prefix ``native: ...``).
        max_pending_bytes: image bytes held in incomplete frames at most (memory bound; the
            oldest incomplete frame goes first).
        max_poses: poses kept ahead of their images at most.
    """

    stats: RecordingStats = field(default_factory=RecordingStats)
    max_pending_bytes: int = 1 << 30
    max_poses: int = 100_000
    _parts: dict[int, _Partial] = field(default_factory=dict)
    _pending_bytes: int = 0
    _poses: dict[int, Pose] = field(default_factory=dict)
    _last_out: int | None = None

    def add_image(self, camera: str, stamp_ns: int, rgb: np.ndarray) -> list[StereoFrame]:
        stamp_ns = int(stamp_ns)
        if self._is_late(stamp_ns, f'{camera} image'):
            return []
        while self._parts and self._pending_bytes + rgb.nbytes > self.max_pending_bytes:
            oldest = min(self._parts)
            if stamp_ns < oldest:
                self.stats.drop(f'native: {camera} image older than the pending frames')
                return []
            self._drop(oldest, self._pop(oldest))
        part = self._parts.setdefault(stamp_ns, _Partial())
        if camera == 'left':
            part.left = rgb
        else:
            part.right = rgb
        self._pending_bytes += rgb.nbytes
        return self._emit(stamp_ns)

    def _pop(self, stamp_ns: int) -> _Partial:
        part = self._parts.pop(stamp_ns)
        self._pending_bytes -= sum(v.nbytes for v in (part.left, part.right) if v is not None)
        return part

    def add_pose(self, stamp_ns: int, T_ned_body: Pose) -> list[StereoFrame]:  # noqa: N803
        stamp_ns = int(stamp_ns)
        if self._is_late(stamp_ns, 'pose'):
            return []
        if len(self._poses) >= self.max_poses:
            self._poses.pop(min(self._poses))
            self.stats.drop('native: pose without images (too many ahead)')
        self._poses[stamp_ns] = T_ned_body
        return self._emit(stamp_ns) if stamp_ns in self._parts else []

    def finish(self) -> None:
        """Count what never completed (end of recording)."""
        for stamp in sorted(self._parts):
            self._drop(stamp, self._pop(stamp))
        self._poses.clear()

    def _is_late(self, stamp_ns: int, what: str) -> bool:
        if self._last_out is not None and stamp_ns <= self._last_out:
            self.stats.drop(f'native: late or repeated {what}')
            return True
        return False

    def _drop(self, stamp_ns: int, part: _Partial) -> None:
        self.stats.drop(f'native: incomplete frame (no {part.missing(stamp_ns in self._poses)})')
        self._poses.pop(stamp_ns, None)

    def _emit(self, stamp_ns: int) -> list[StereoFrame]:
        part = self._parts.get(stamp_ns)
        pose = self._poses.get(stamp_ns)
        if part is None or part.left is None or part.right is None or pose is None:
            return []
        for older in sorted(s for s in self._parts if s < stamp_ns):
            self._drop(older, self._pop(older))
        for older in [s for s in self._poses if s < stamp_ns]:
            del self._poses[older]  # a pose whose images never came: not a frame, not counted
        self._pop(stamp_ns)
        del self._poses[stamp_ns]
        self._last_out = stamp_ns
        return [StereoFrame(stamp_ns, part.left, part.right, pose)]
