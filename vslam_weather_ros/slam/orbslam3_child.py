"""The child process that holds ORB-SLAM3 (``python -m vslam_weather_ros.slam.orbslam3_child``).

ORB-SLAM3 can die of SIGSEGV or abort (``Sophus ensure failed``), which no ``try`` catches;
so it lives alone in this process and the parent (:mod:`.orbslam3_runner`) turns its death into
a tracking failure.  This is the only module that imports ``orbslam3`` (PyPI
``orbslam3-python``, GPL-3), and only when run.  ORB-SLAM3's own printing (fd 1 and 2) goes to
the log file the parent names, so the parent can quote its last words.

Protocol on the inherited socket (``multiprocessing.connection``), parent -> child:
``('frame', index, stamp_ns, height, width)`` then two ``send_bytes`` (grey left, right);
``('finish', still_s, max_wait_s)``.  Child -> parent: ``('ready', info)``, ``('frame', index,
state, T_cw | None, keyframes, process_ms)``, ``('trajectory', [(t_s, T_cw as 16 floats), ...],
settle)`` (:class:`Settle` as a dict), or ``('error', message)`` for an error it could report
before dying.

Lifetime.  The parent alone decides when the child ends: it closes the socket (the child then
exits at once, ``os._exit``, without ORB-SLAM3's slow and crash-prone teardown) or kills it.
So the child ignores SIGINT/SIGTERM: a terminal's Ctrl-C reaches the whole process group, and
a frame cut short by it would read as an ORB-SLAM3 crash.  It dies with its parent
(``PR_SET_PDEATHSIG``), so even a SIGKILLed node leaves no ORB-SLAM3 running.
"""

from __future__ import annotations

import argparse
import ctypes
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection
import os
import signal
import sys
import time
from typing import Any, Callable

import numpy as np


def _redirect_output(log_path: str) -> None:
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = os.fdopen(1, 'w', buffering=1, closefd=False)
    sys.stderr = os.fdopen(2, 'w', buffering=1, closefd=False)


#: ``prctl`` option: signal sent to this process when its parent (thread) exits.
PR_SET_PDEATHSIG = 1


def _tie_to_parent(parent_pid: int) -> None:
    """Ignore the process group's stop signals; get SIGKILL when the parent dies."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the socket's EOF still ends us
        pass
    if parent_pid and os.getppid() != parent_pid:  # the parent died before prctl
        os._exit(0)


def _pose16(mat: Any) -> list[float] | None:
    arr = np.asarray(mat, dtype=np.float64)
    if arr.shape != (4, 4) or not np.isfinite(arr).all():
        return None
    return arr.ravel().tolist()


@dataclass(frozen=True)
class Settle:
    """How the final trajectory was read: after ``waited_s``, still for the last ``still_s``."""

    waited_s: float
    reads: int
    settled: bool  # False: ``max_wait_s`` ran out while it still moved


#: How often the trajectory is read again while waiting for it to settle.
SETTLE_POLL_S = 0.5


def read_settled(read: Callable[[], list], *, still_s: float, max_wait_s: float,
                 poll_s: float = SETTLE_POLL_S, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> tuple[list, Settle]:
    """The trajectory once it has not changed for ``still_s`` (at most ``max_wait_s``).

    Why wait: after the last frame ORB-SLAM3 is not done.  Local mapping still refines the
    newest keyframes, and a loop closed near the end starts a global bundle adjustment in its
    own thread, which rewrites every pose when it finishes.  Read at once, urban_fog_75's
    trajectory (loop at frame 2790) scored 0.808 m; 5 s later, after the adjustment,
    0.768 m, then unchanged to 60 s (2026-12-22).  The binding offers no "busy" flag, so the
    test is the trajectory itself: read until two reads ``still_s`` apart are equal.
    """
    start = clock()
    last, reads, since = read(), 1, clock()
    while clock() - since < still_s:
        if clock() - start >= max_wait_s:
            return last, Settle(clock() - start, reads, False)
        sleep(poll_s)
        now = read()
        reads += 1
        if now != last:
            last, since = now, clock()
    return last, Settle(clock() - start, reads, True)


def serve(conn: Connection, vocabulary: str, settings: str) -> int:
    import orbslam3

    system = orbslam3.System(vocabulary, settings, orbslam3.Sensor.STEREO)
    system.set_use_viewer(False)
    if not system.initialize():
        conn.send(('error', f'ORB-SLAM3 did not initialise with vocabulary {vocabulary} and '
                            f'settings {settings} (see its log)'))
        return 1
    conn.send(('ready', {'version': getattr(orbslam3, '__version__', '?'), 'pid': os.getpid()}))
    ok_state = orbslam3.TrackingState.OK
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the parent is done with us (or gone): nothing left to report
            sys.stdout.flush()
            os._exit(0)
        if msg[0] == 'finish':
            _, still_s, max_wait_s = msg
            points, settle = read_settled(
                lambda: [(float(t), _pose16(T)) for t, T in system.get_trajectory_points()],
                still_s=still_s, max_wait_s=max_wait_s)
            conn.send(('trajectory', points, asdict(settle)))
            print(f'orbslam3_child: trajectory sent after {settle.waited_s:.1f} s '
                  f'({settle.reads} reads, {"settled" if settle.settled else "still moving"}),'
                  ' shutting down', flush=True)
            system.shutdown()
            return 0
        _, index, stamp_ns, height, width = msg
        left = np.frombuffer(conn.recv_bytes(), np.uint8).reshape(height, width)
        right = np.frombuffer(conn.recv_bytes(), np.uint8).reshape(height, width)
        t0 = time.perf_counter()
        system.process_image_stereo(left, right, stamp_ns * 1e-9)
        ms = (time.perf_counter() - t0) * 1e3
        state = system.get_tracking_state()
        pose = _pose16(system.get_frame_pose()) if state == ok_state else None
        keyframes = int(system.get_map_info().num_keyframes)
        conn.send(('frame', index, str(state).rsplit('.', 1)[-1], pose, keyframes, ms))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='orbslam3_child')
    p.add_argument('--fd', type=int, required=True, help='inherited socket to the parent')
    p.add_argument('--vocabulary', required=True)
    p.add_argument('--settings', required=True)
    p.add_argument('--log', required=True)
    p.add_argument('--parent', type=int, default=0, help='pid of the parent (0: not checked)')
    args = p.parse_args(argv)
    _tie_to_parent(args.parent)
    _redirect_output(args.log)
    conn = Connection(args.fd)
    try:
        return serve(conn, args.vocabulary, args.settings)
    except Exception as err:  # reported to the parent, then the traceback goes to the log
        try:
            conn.send(('error', f'{type(err).__name__}: {err}'))
        except OSError:
            pass
        raise


if __name__ == '__main__':
    sys.exit(main())
