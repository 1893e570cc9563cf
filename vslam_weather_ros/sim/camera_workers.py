"""Render the two cameras of a drive in two processes, one per core, from the main's physics.

Why: on a CPU rasteriser (Mesa llvmpipe) a stereo pair is two ~20 ms renders that run one after
the other in the thread that issues the GL calls; llvmpipe's own threads only share the
fragment work (``LP_NUM_THREADS`` 1 -> 2 gained ~1.2x).  Two processes, each with its own world,
GL context and weather hooks, render the left and the right camera at the same time; each also
encodes its PNG, so the main process only steps the physics (< 1 ms a frame), sends the state
vector (time, qpos, qvel, ...: a few hundred bytes) and hands the PNG bytes to the writer.

Why the pixels are the same as in one process: a worker builds the same world from the same
:class:`~vslam_weather_ros.sim.simulator.SimConfig`, loads the main's exact state
(``mj_setState`` + ``mj_forward``: every pose and camera is a function of it) and renders with
hooks that are functions of (seed, simulated time, camera pose); particles keep no state
between frames.  ``test_camera_workers`` checks the bytes against the single-process renderer.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
import multiprocessing
from multiprocessing.connection import Connection
import os
import signal
from typing import Any

import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.simulator import SimConfig

#: llvmpipe threads per camera process: 0 renders in the calling thread, which measured
#: fastest when every core already runs one renderer (no rasteriser threads to switch to).
WORKER_LP_THREADS = '0'


def _serve(conn: Connection, config: SimConfig, camera: int, png_level: int,
           write_depth: bool) -> None:
    """Camera process: build the world, then render+encode one camera per received state."""
    # Ctrl-C reaches the whole process group: the main process alone handles it (drops the
    # partial sequence, then stops us with None); a closed pipe also ends this loop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault('MUJOCO_GL', 'egl')
    os.environ['LP_NUM_THREADS'] = WORKER_LP_THREADS  # read when the GL context is made
    try:
        from vslam_weather_ros.formats import png
        from vslam_weather_ros.formats.native import depth_to_png_mm
        from vslam_weather_ros.sim.render import StereoFrameBuffers
        from vslam_weather_ros.sim.simulator import Simulator

        sim = Simulator(replace(config, render=False))
        renderer = sim.build_renderer()
        buffers = StereoFrameBuffers.allocate(config.rig.width, config.rig.height)
        rgb, depth = buffers.rgb(camera), buffers.depth(camera)
    except Exception as err:  # noqa: BLE001 - reported to the main process as one line
        conn.send(('error', f'camera process {camera}: {type(err).__name__}: {err}'))
        return
    conn.send(('ready', None))
    try:
        while True:
            message = conn.recv()
            if message is None:
                break
            index, state = message
            sim.load_state(state)
            renderer.render_camera(sim.data, camera, rgb, depth)
            rgb_png = png.encode_rgb8(rgb, png_level)
            depth_png = (png.encode_grey16(depth_to_png_mm(depth), png_level)
                         if write_depth else None)
            conn.send((index, rgb_png, depth_png))
    except EOFError:
        pass  # the main process went away: nothing left to do
    except Exception as err:  # noqa: BLE001
        conn.send(('error', f'camera process {camera}: {type(err).__name__}: {err}'))
    finally:
        renderer.close()


class CameraProcesses:
    """Two camera processes fed with physics states; results come back in submit order.

    Args:
        config: the drive (the same as the main simulator's; the processes rebuild its world).
        png_level: zlib level of the RGB (and depth) PNGs.
        write_depth: also return depth PNGs (uint16 mm).
        in_flight: frames submitted ahead of the one being collected (keeps both busy).

    Raises:
        SceneError: a process could not build its world or GL context, or failed later.
    """

    def __init__(self, config: SimConfig, *, png_level: int = 1, write_depth: bool = False,
                 in_flight: int = 2) -> None:
        self.in_flight = max(1, in_flight)
        context = multiprocessing.get_context('spawn')  # no GL/EGL state inherited
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._queued: deque[int] = deque()
        for camera in (0, 1):
            ours, theirs = context.Pipe(duplex=True)
            proc = context.Process(target=_serve, name=f'camera-{camera}', daemon=True,
                                   args=(theirs, config, camera, png_level, write_depth))
            proc.start()
            theirs.close()
            self._conns.append(ours)
            self._procs.append(proc)
        try:
            for conn in self._conns:
                self._expect(conn, 'ready')
        except BaseException:
            self.close()
            raise

    def _expect(self, conn: Connection, tag: str) -> Any:
        try:
            message = conn.recv()
        except EOFError:
            raise SceneError(
                'a camera process exited early (see its stderr); a script that generates must '
                "guard its entry with if __name__ == '__main__': (multiprocessing spawn "
                're-imports it)') from None
        if message[0] == 'error':
            raise SceneError(message[1])
        if tag == 'ready' and message[0] != 'ready':
            raise SceneError(f'camera process sent {message[0]!r} before ready')
        return message

    @property
    def pending(self) -> int:
        return len(self._queued)

    def submit(self, index: int, state: np.ndarray) -> None:
        """Send frame ``index``'s physics state (``Simulator.state()``) to both cameras."""
        for conn in self._conns:
            conn.send((index, state))
        self._queued.append(index)

    def collect(self) -> tuple[int, bytes, bytes, bytes | None, bytes | None]:
        """The oldest submitted frame: (index, left PNG, right PNG, left depth, right depth)."""
        index = self._queued.popleft()
        out = []
        for conn in self._conns:
            got = self._expect(conn, 'frame')
            if got[0] != index:
                raise SceneError(f'camera process answered frame {got[0]}, expected {index}')
            out.append(got)
        (_, left, left_depth), (_, right, right_depth) = out
        return index, left, right, left_depth, right_depth

    def close(self) -> None:
        """Stop both processes (idempotent); frames still queued are dropped."""
        for conn in self._conns:
            try:
                for _ in self._queued:  # a process blocked sending a result reads nothing
                    if conn.poll(10):
                        conn.recv()
                conn.send(None)
            except (OSError, ValueError, EOFError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
        self._queued.clear()

    def __enter__(self) -> CameraProcesses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ['CameraProcesses', 'WORKER_LP_THREADS']
