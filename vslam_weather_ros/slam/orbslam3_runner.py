"""Run ORB-SLAM3 (stereo) over frames in a child process; a crash or hang is a result, not ours.

:class:`Orbslam3Process` starts :mod:`.orbslam3_child` with the vocabulary and the settings
``export --to euroc`` writes (:func:`vslam_weather_ros.formats.euroc.orbslam3_settings`), feeds
it grey stereo pairs and gets back, per frame, the tracking state and the left camera's
``T_cw``.  When the child dies (SIGSEGV, SIGABRT from a failed Sophus check, any exit) or stops
answering for ``frame_timeout_s``, the call raises :class:`ChildFailure` naming the frame, the
signal and ORB-SLAM3's last log line; callers record it as a tracking failure and keep the
poses they already have.  :func:`run_sequence` does that for a native sequence folder (the
offline ``orbslam3 --seq`` and ``sweep --slam orbslam3``); the ``orbslam3`` ROS node feeds the
same process from DDS.

Poses: ORB-SLAM3 reports ``T_cw`` of the left optical frame in the first camera's frame; the
trajectory is turned into ``map`` -> ``base_link`` through the rig
(:func:`vslam_weather_ros.evaluation.trajectory.optical_to_base`).  At the end the child's
final trajectory (``get_trajectory_points``: after local BA and loop closures, as
``CameraTrajectory.txt``) replaces the per-frame poses; after a crash only the per-frame poses
up to the crash exist.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import signal
import socket
import subprocess
import sys
import time
from typing import Callable, Sequence

import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ParameterError, VslamWeatherError
from vslam_weather_ros.pipes import pipe_errors_not_fatal
from vslam_weather_ros.slam.orbslam3_log import (
    event_frames, log_events, LogWatcher, LOOP, MapEvent, MapEventLog, MERGE)
from vslam_weather_ros.slam.workdir import owned_temp_dir

#: States ORB-SLAM3 reports (``Tracking::eTrackingState``).
TRACKED = 'OK'
NOT_STARTED = ('SYSTEM_NOT_READY', 'NO_IMAGES_YET', 'NOT_INITIALIZED')
#: The final trajectory is read once unchanged for SETTLE_STILL_S, waiting at most
#: SETTLE_MAX_S after the last frame (``orbslam3_child.read_settled`` says why).
SETTLE_STILL_S = 3.0
SETTLE_MAX_S = 60.0


def orbslam3_available() -> str | None:
    """None when ``orbslam3`` can be imported here, else why not (without importing it)."""
    import importlib.util

    if importlib.util.find_spec('orbslam3') is None:
        return ('the optional ORB-SLAM3 back-end is not installed: run ./scripts/setup '
                '--with-orbslam3 (installs orbslam3-python, GPL-3)')
    return None


class ChildFailure(VslamWeatherError):
    """The ORB-SLAM3 process died or hung; a tracking failure of ORB-SLAM3, not bad input."""

    def __init__(self, kind: str, frame: int | None, detail: str) -> None:
        where = f' at frame {frame}' if frame is not None else ''
        super().__init__(f'ORB-SLAM3 {kind}{where}' + (f': {detail}' if detail else ''))
        self.kind = kind
        self.frame = frame
        self.detail = detail


@dataclass(frozen=True)
class FrameReply:
    index: int
    stamp_ns: int
    state: str
    T_cw: np.ndarray | None  # noqa: N815 - left camera pose (world -> camera), 4x4
    keyframes: int
    process_ms: float


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f'signal {-code}'


_FAILURE_WORDS = re.compile(r'fail|error|what\(\)|terminate|segmentation|abort|assert', re.I)


def _failure_line(path: Path, max_chars: int = 160) -> str:
    """The one line of ORB-SLAM3's output that says why it died, for a table cell.

    Its last lines are often two of one message (Sophus: the function signature, then
    ``SO3::exp failed! omega: -nan ...``) and the tracking chatter before them; the last line
    that reads like a failure says it, else the last line. The whole output stays in the run's
    ``orbslam3.log``.
    """
    try:
        text = path.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    lines = [ln.strip() for ln in text if ln.strip()]
    failures = [ln for ln in lines if _FAILURE_WORDS.search(ln)]
    reason = (failures or lines or [''])[-1]
    return reason if len(reason) <= max_chars else reason[:max_chars - 3] + '...'


class Orbslam3Process:
    """One ORB-SLAM3 stereo system in a child process.

    Args:
        vocabulary: DBoW2 text vocabulary (:mod:`.vocabulary`, or an official ``ORBvoc.txt``).
        rig: the stereo rig (settings are generated from it, as ``export --to euroc``).
        rate_hz: camera rate for the settings.
        log_path: where ORB-SLAM3's own output goes (default: a temporary file).
        start_timeout_s: vocabulary loading and set-up (an official ORBvoc.txt takes ~10 s).
        frame_timeout_s: longest wait for one frame's answer before it counts as a hang.
        wait: wait for ORB-SLAM3 to be ready here; ``False``: the caller calls
            :meth:`wait_ready` (another thread may :meth:`kill` the child meanwhile).
        loop_closing: ``False`` switches ORB-SLAM3's loop closing thread off (``loopClosing:
            0``): the upstream abort ``SO3::exp failed! omega: -nan`` came from it (urban_rain_100,
            900 frames: 3 of 3 runs aborted at frames 356-460 with it, 3 of 3 finished without).
        sim3_guard: preload :mod:`.sim3_guard` into the child, which turns that abort (a
            degenerate RANSAC sample in loop detection) into a skipped sample.  Without a C
            compiler to build it the child runs unguarded, said once on stderr;
            :attr:`guarded` tells which.
    """

    def __init__(self, vocabulary: Path | str, rig: StereoRig, rate_hz: float, *,
                 log_path: Path | str | None = None, start_timeout_s: float = 300.0,
                 frame_timeout_s: float = 60.0, wait: bool = True,
                 loop_closing: bool = True, sim3_guard: bool = True) -> None:
        from multiprocessing.connection import Connection

        from vslam_weather_ros.formats.euroc import orbslam3_settings

        why = orbslam3_available()
        if why:
            raise ParameterError(why)
        self.rig = rig
        self.frame_timeout_s = frame_timeout_s
        self._tmp = owned_temp_dir('orbslam3_')
        work = Path(self._tmp.name)
        self.settings_path = work / 'orbslam3_stereo.yaml'
        self.settings_path.write_text(orbslam3_settings(rig, rate_hz, loop_closing=loop_closing))
        self.log_path = Path(log_path) if log_path else work / 'orbslam3.log'
        self.log_path.write_text('')
        ours, theirs = socket.socketpair()
        cmd = [sys.executable, '-m', 'vslam_weather_ros.slam.orbslam3_child',
               '--fd', str(theirs.fileno()), '--vocabulary', str(vocabulary),
               '--settings', str(self.settings_path), '--log', str(self.log_path),
               '--parent', str(os.getpid())]
        env = self._guarded_env() if sim3_guard else None
        self.guarded = env is not None
        self.proc = subprocess.Popen(cmd, pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
                                     env=env)
        theirs.close()
        self._conn = Connection(ours.detach())
        self.frames_sent = 0
        self.last_index: int | None = None
        #: How :meth:`finish` read the trajectory (``orbslam3_child.Settle`` as a dict).
        self.settle: dict | None = None
        self.events: dict[str, int] = {}
        #: ORB-SLAM3's map events, dated by the frame tracked when they were read
        #: (:mod:`.orbslam3_log`).
        self.map_log = MapEventLog()
        self._watcher = LogWatcher(self.log_path)
        self.info: dict = {}
        if wait:
            self.wait_ready(start_timeout_s)

    @staticmethod
    def _guarded_env() -> dict[str, str] | None:
        from vslam_weather_ros.slam.sim3_guard import build_guard, preload_env

        build = build_guard()
        if build.path is None:
            _say_once(f'ORB-SLAM3 runs without the Sim3 abort guard: {build.reason}')
            return None
        return preload_env(build.path)

    def wait_ready(self, timeout_s: float = 300.0) -> None:
        """Wait until ORB-SLAM3 has loaded the vocabulary; ChildFailure if it does not."""
        try:
            self.info = self._expect('ready', timeout_s, frame=None)[1]
        except ChildFailure:
            self._conn.close()
            self._tmp.cleanup()
            raise

    def kill(self) -> None:
        """SIGKILL the child (from any thread); a pending wait then raises ChildFailure."""
        if self.proc.poll() is None:
            self.proc.kill()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _failure(self, frame: int | None, timed_out: bool,
                 waited_s: float | None = None) -> ChildFailure:
        if timed_out and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
            return ChildFailure('hang', frame, f'no answer in {waited_s:g} s (killed); log: '
                                f'{_failure_line(self.log_path)}')
        try:
            code = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        kind = f'crash ({_signal_name(code)})' if code < 0 else f'exit (code {code})'
        return ChildFailure(kind, frame, _failure_line(self.log_path))

    def _expect(self, kind: str, timeout_s: float, frame: int | None) -> tuple:
        try:
            ready = self._conn.poll(timeout_s)
            if not ready:
                raise self._failure(frame, timed_out=True, waited_s=timeout_s)
            msg = self._conn.recv()
        except (EOFError, OSError, ConnectionError):
            raise self._failure(frame, timed_out=False) from None
        if msg[0] == 'error':
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            raise ChildFailure('error', frame, str(msg[1]))
        if msg[0] != kind:
            raise ChildFailure('protocol error', frame, f'expected {kind}, got {msg[0]}')
        return msg

    def track(self, index: int, stamp_ns: int, left_gray: np.ndarray,
              right_gray: np.ndarray) -> FrameReply:
        """Feed one rectified grey pair; returns ORB-SLAM3's state after it."""
        left = np.ascontiguousarray(left_gray, dtype=np.uint8)
        right = np.ascontiguousarray(right_gray, dtype=np.uint8)
        if left.ndim != 2 or left.shape != right.shape:
            raise ParameterError(f'stereo pair {left.shape} / {right.shape}: need two grey '
                                 f'images of one size')
        try:
            self._conn.send(('frame', index, int(stamp_ns), *left.shape))
            self._conn.send_bytes(left.reshape(-1).data)
            self._conn.send_bytes(right.reshape(-1).data)
        except (OSError, ConnectionError):
            raise self._failure(index, timed_out=False) from None
        self.frames_sent += 1
        self.last_index = index
        _, got, state, pose, keyframes, ms = self._expect('frame', self.frame_timeout_s, index)
        self.map_log.feed(self._watcher.new_lines(), index)
        T_cw = np.asarray(pose).reshape(4, 4) if pose is not None else None  # noqa: N806
        return FrameReply(got, int(stamp_ns), state, T_cw, keyframes, ms)

    def finish(self, *, still_s: float = SETTLE_STILL_S, max_wait_s: float = SETTLE_MAX_S,
               timeout_s: float = 120.0) -> list[tuple[float, np.ndarray | None]]:
        """The final trajectory ``[(t_s, T_cw)]`` once it has settled, then ORB-SLAM3 shuts down.

        How long it took to settle is :attr:`settle` (``orbslam3_child.read_settled``).
        """
        try:
            self._conn.send(('finish', still_s, max_wait_s))
        except (OSError, ConnectionError):
            raise self._failure(self.last_index, timed_out=False) from None
        _, points, self.settle = self._expect('trajectory', max_wait_s + timeout_s,
                                              self.last_index)
        return [(t, np.asarray(p).reshape(4, 4) if p is not None else None) for t, p in points]

    def close(self, timeout_s: float = 30.0) -> int | None:
        """Wait for the child to end (kill it after ``timeout_s``); returns its exit code."""
        try:
            self._conn.close()
        except OSError:
            pass
        if self.proc.poll() is None:
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.last_index is not None:  # printed after the last answer (final closures)
            self.map_log.feed(self._watcher.new_lines(), self.last_index)
        self.events = log_events(self.log_path)
        return self.proc.returncode

    def cleanup(self) -> None:
        """Remove the settings (and the log, when it was not placed elsewhere)."""
        self._tmp.cleanup()

    def __enter__(self) -> Orbslam3Process:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._tmp.cleanup()


_said: set[str] = set()


def _say_once(message: str) -> None:
    if message not in _said:
        _said.add(message)
        print(f'warning: {message}', file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- offline runs

@dataclass
class Orbslam3Run:
    """What one run over a sequence produced (also the sweep's row details)."""

    sequence: str
    stamps_ns: np.ndarray
    states: list[str] = field(default_factory=list)
    frame_T_cw: list[np.ndarray | None] = field(default_factory=list)  # noqa: N815
    final_T_cw: dict[int, np.ndarray] | None = None  # noqa: N815 - frame index -> T_cw
    process_ms: list[float] = field(default_factory=list)
    failure: ChildFailure | None = None
    events: dict[str, int] = field(default_factory=dict)
    #: ORB-SLAM3's map events, dated (:mod:`.orbslam3_log`).
    map_events: list[MapEvent] = field(default_factory=list)
    wall_s: float = 0.0
    guarded: bool = False  # the Sim3 abort guard was preloaded (:mod:`.sim3_guard`)
    settle: dict | None = None  # how the final trajectory was read (``Orbslam3Process.settle``)

    @property
    def frames(self) -> int:
        return len(self.states)

    @property
    def tracked(self) -> int:
        return sum(s == TRACKED for s in self.states)

    @property
    def lost(self) -> int:
        """Frames after the first tracked one that were not tracked (LOST, RECENTLY_LOST...)."""
        try:
            first = self.states.index(TRACKED)
        except ValueError:
            return 0
        return sum(s != TRACKED for s in self.states[first:])

    @property
    def ms_per_frame(self) -> float:
        return float(np.mean(self.process_ms)) if self.process_ms else 0.0

    def camera_poses(self, *, online: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(stamps_ns, T_cw stack) of the best trajectory there is: final, else per frame.

        ``online``: always the per-frame poses as tracked (before later bundle adjustment and
        loop closures moved them), e.g. to tell a false loop closure from drift.
        """
        if self.final_T_cw and not online:
            idx = sorted(self.final_T_cw)
            return self.stamps_ns[idx], np.stack([self.final_T_cw[i] for i in idx])
        idx = [i for i, T in enumerate(self.frame_T_cw) if T is not None]
        if not idx:
            return np.zeros(0, np.int64), np.zeros((0, 4, 4))
        return self.stamps_ns[idx], np.stack([self.frame_T_cw[i] for i in idx])

    def trajectory(self, rig: StereoRig, *, online: bool = False):  # -> Trajectory | None
        """``map`` -> ``base_link`` (the rig's left camera mount), None without any pose."""
        from vslam_weather_ros.evaluation.trajectory import optical_to_base, Trajectory

        stamps, T_cw = self.camera_poses(online=online)  # noqa: N806
        if not len(stamps):
            return None
        T_wc = np.linalg.inv(T_cw)  # noqa: N806
        cam = Trajectory.from_matrices(stamps, T_wc, frame_id='left_optical_0',
                                       child_frame_id='left_optical', source=self.sequence)
        return optical_to_base(cam, rig)

    def stats(self) -> dict:
        state_counts = Counter(self.states)
        return {
            'frames': self.frames, 'tracked': self.tracked, 'lost': self.lost,
            'untracked': len(self.stamps_ns) - self.tracked,  # incl. frames never fed
            'never_initialised': self.tracked == 0,
            'states': dict(state_counts), 'ms_per_frame': self.ms_per_frame,
            'crash': str(self.failure) if self.failure else '',
            'crash_frame': self.failure.frame if self.failure else None,
            'final_trajectory': self.final_T_cw is not None, **self.events,
            'loop_frames': self.event_frames(LOOP), 'merge_frames': self.event_frames(MERGE),
            'map_events': [e.as_list() for e in self.map_events], 'sim3_guard': self.guarded,
            'trajectory_settle': self.settle, 'wall_s': self.wall_s}

    def event_frames(self, kind: str) -> list[int]:
        return event_frames(self.map_events, kind)

    def summary(self) -> str:
        ev = self.events
        frames = sorted(self.event_frames(LOOP) + self.event_frames(MERGE))
        dated = f' (at frames {", ".join(map(str, frames))})' if frames else ''
        text = (f'{self.frames} frames, {self.tracked} tracked, {self.lost} lost, '
                f'{ev.get("new_maps", 0)} new maps, {ev.get("loops", 0)} loops{dated}, '
                f'{self.ms_per_frame:.1f} ms/frame')
        return text + (f'; {self.failure}' if self.failure else '')


def match_stamps(times_s: Sequence[float], stamps_ns: np.ndarray,
                 tolerance_ns: int = 1_000_000) -> list[int | None]:
    """Frame index of each ORB-SLAM3 time (float seconds lose ns: nearest within 1 ms)."""
    order = np.argsort(stamps_ns)
    sorted_ns = stamps_ns[order]
    out: list[int | None] = []
    for t in times_s:
        t_ns = int(round(t * 1e9))
        pos = int(np.searchsorted(sorted_ns, t_ns))
        best = None
        for cand in (pos - 1, pos):
            if 0 <= cand < len(sorted_ns) and abs(int(sorted_ns[cand]) - t_ns) <= tolerance_ns:
                if best is None or abs(int(sorted_ns[cand]) - t_ns) < abs(
                        int(sorted_ns[best]) - t_ns):
                    best = cand
        out.append(int(order[best]) if best is not None else None)
    return out


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """RGB -> grey as ORB-SLAM3 converts its BGR input (``Camera.RGB: 0``)."""
    import cv2

    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


Observer = Callable[[Orbslam3Process, FrameReply], None]


def run_sequence(path: Path | str, vocabulary: Path | str, *, max_frames: int | None = None,
                 log_path: Path | str | None = None, frame_timeout_s: float = 60.0,
                 observer: Observer | None = None, loop_closing: bool = True,
                 sim3_guard: bool = True) -> tuple[Orbslam3Run, StereoRig]:
    """ORB-SLAM3 over a native sequence folder; its crashes and hangs are in the result.

    Raises:
        ChildFailure: only when ORB-SLAM3 does not start at all (e.g. an unusable vocabulary).
    """
    from vslam_weather_ros.formats.native import open_sequence

    seq = open_sequence(Path(path))
    rate_hz = seq.meta.rate_hz if seq.meta else 30.0
    count = len(seq) if max_frames is None else min(len(seq), max_frames)
    stamps = seq.stamps_ns[:count]
    run = Orbslam3Run(seq.sequence_id, stamps)
    t0 = time.perf_counter()
    proc = None
    log = Path(log_path) if log_path else None
    with pipe_errors_not_fatal():  # a dead child: EPIPE, not our silent death
        try:
            proc = Orbslam3Process(vocabulary, seq.rig, rate_hz, log_path=log,
                                   frame_timeout_s=frame_timeout_s, loop_closing=loop_closing,
                                   sim3_guard=sim3_guard)
            log = proc.log_path
            run.guarded = proc.guarded
            for i in range(count):
                left, right = seq.read_images(i)
                reply = proc.track(i, int(stamps[i]), to_gray(left), to_gray(right))
                run.states.append(reply.state)
                run.frame_T_cw.append(reply.T_cw)
                run.process_ms.append(reply.process_ms)
                if observer is not None:
                    observer(proc, reply)
            points = proc.finish()
            run.settle = proc.settle
            idx = match_stamps([t for t, _ in points], stamps)
            run.final_T_cw = {i: T for i, (_, T) in zip(idx, points) if i is not None and
                              T is not None}
        except ChildFailure as failure:
            if failure.frame is None and not run.states:
                raise  # ORB-SLAM3 never started (bad vocabulary or settings): no tracking result
            run.failure = failure
            if failure.frame is not None and len(run.states) == failure.frame:
                run.states.append('CRASHED')
                run.frame_T_cw.append(None)
        finally:
            if proc is not None:
                proc.close()
                run.events = proc.events
                run.map_events = list(proc.map_log.events)
                proc.cleanup()
    run.wall_s = time.perf_counter() - t0
    return run, seq.rig
