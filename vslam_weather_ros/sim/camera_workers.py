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

Two outputs: ``png`` (generation: each process encodes its PNG and sends the bytes) and
``shared`` (the live sim node: each process renders straight into a ring of RGB images in
shared memory and sends only the frame index; the node's image messages take their ``data``
from that ring, so the pixels are written once by the renderer and copied once, by rclpy, into
the outgoing message: no pickling, no pipe, no intermediate array).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
import multiprocessing
from multiprocessing.connection import Connection
from multiprocessing.sharedctypes import RawArray
import os
import signal
from typing import Any, Iterator

import numpy as np

from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim.simulator import SimConfig, SimFrame, Simulator
from vslam_weather_ros.weather import WeatherParams

#: llvmpipe threads per camera process: 0 renders in the calling thread, which measured
#: fastest when every core already runs one renderer (no rasteriser threads to switch to).
WORKER_LP_THREADS = '0'
#: What a camera process hands back (see the module docstring).
OUTPUTS = ('png', 'shared')


@dataclass(frozen=True)
class SharedImageRing:
    """``slots`` HxWx3 uint8 images of one camera in shared memory (slot = frame index % slots).

    A ``multiprocessing`` RawArray: passed to the spawned camera process at its start, backed
    by an unlinked file, so nothing is left in /dev/shm however the processes end.
    """

    raw: Any
    slots: int
    height: int
    width: int

    @classmethod
    def allocate(cls, height: int, width: int, slots: int) -> SharedImageRing:
        return cls(RawArray('B', slots * height * width * 3), slots, height, width)

    def view(self, index: int) -> np.ndarray:
        """The image of frame ``index`` (a view: no copy)."""
        size = self.height * self.width * 3
        flat = np.frombuffer(self.raw, dtype=np.uint8, count=size,
                             offset=(index % self.slots) * size)
        return flat.reshape(self.height, self.width, 3)


@dataclass(frozen=True)
class StereoImages:
    """One frame's RGB pair as views of the shared rings (``SimFrame.buffers`` of live frames).

    Valid until the next frame is requested from :func:`live_frames`.
    """

    left_rgb: np.ndarray
    right_rgb: np.ndarray


def _serve(conn: Connection, config: SimConfig, camera: int, png_level: int,
           write_depth: bool, ring: SharedImageRing | None = None) -> None:
    """Camera process: build the world, then render (+encode) one camera per received state.

    A :class:`WeatherParams` message replaces the weather hooks for the frames after it.
    """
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
            if isinstance(message, WeatherParams):
                sim.set_weather(message, renderer)
                continue
            index, state = message
            sim.load_state(state)
            if ring is not None:
                renderer.render_camera(sim.data, camera, ring.view(index), depth)
                conn.send((index, None, None))
                continue
            renderer.render_camera(sim.data, camera, rgb, depth)
            rgb_png = png.encode_rgb8(rgb, png_level)
            depth_png = (png.encode_grey16(depth_to_png_mm(depth), png_level)
                         if write_depth else None)
            conn.send((index, rgb_png, depth_png))
    except (EOFError, ConnectionError):
        # The main process went away: EOF while we wait for a state, a broken pipe (or reset)
        # when it was killed while we rendered.  Nothing is left to answer.
        pass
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
        output: ``png`` (:meth:`collect`) or ``shared`` (:meth:`collect_images`).

    Raises:
        SceneError: a process could not build its world or GL context, or failed later.
    """

    def __init__(self, config: SimConfig, *, png_level: int = 1, write_depth: bool = False,
                 in_flight: int = 2, output: str = 'png') -> None:
        if output not in OUTPUTS:
            raise SceneError(f'camera processes: output {output!r} is not one of {OUTPUTS}')
        self.in_flight = max(1, in_flight)
        self.output = output
        # Slots: the frames in flight, the one being collected, and the one the caller still
        # holds while the next is submitted (views stay valid until the next collect).
        self._rings = ([SharedImageRing.allocate(config.rig.height, config.rig.width,
                                                 self.in_flight + 2) for _ in (0, 1)]
                       if output == 'shared' else [None, None])
        context = multiprocessing.get_context('spawn')  # no GL/EGL state inherited
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._queued: deque[int] = deque()
        for camera in (0, 1):
            ours, theirs = context.Pipe(duplex=True)
            proc = context.Process(target=_serve, name=f'camera-{camera}', daemon=True,
                                   args=(theirs, config, camera, png_level, write_depth,
                                         self._rings[camera]))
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

    def set_weather(self, weather: WeatherParams) -> None:
        """Render the frames submitted from now on under ``weather`` (hooks only, no road_*)."""
        for conn in self._conns:
            conn.send(weather)

    def _collect(self, output: str) -> tuple[int, list[tuple[Any, ...]]]:
        if self.output != output:
            raise SceneError(f'camera processes give {self.output} output, not {output}')
        index = self._queued.popleft()
        out = []
        for conn in self._conns:
            got = self._expect(conn, 'frame')
            if got[0] != index:
                raise SceneError(f'camera process answered frame {got[0]}, expected {index}')
            out.append(got)
        return index, out

    def collect(self) -> tuple[int, bytes, bytes, bytes | None, bytes | None]:
        """The oldest submitted frame: (index, left PNG, right PNG, left depth, right depth)."""
        index, ((_, left, left_depth), (_, right, right_depth)) = self._collect('png')
        return index, left, right, left_depth, right_depth

    def collect_images(self) -> tuple[int, StereoImages]:
        """The oldest submitted frame's RGB pair (``shared`` output): views, no copy.

        The views stay valid until the next call (their slots are reused after that).
        """
        index, _ = self._collect('shared')
        left, right = (ring.view(index) for ring in self._rings)
        return index, StereoImages(left, right)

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


def live_frames(sim: Simulator, cameras: CameraProcesses, *,
                loop: bool = False) -> Iterator[SimFrame]:
    """``sim.frames(loop=loop)`` with the images rendered by ``cameras`` (``shared`` output).

    ``sim`` steps the physics only (``render=False``); each frame's state goes to the camera
    processes ``cameras.in_flight`` frames ahead of the one yielded, so both cores render while
    the caller publishes.  ``frame.buffers`` is a :class:`StereoImages` (valid until the next
    frame is requested); every other field is the simulator's own, frame for frame.
    """
    waiting: deque[SimFrame] = deque()
    for frame in sim.frames(loop=loop):
        cameras.submit(frame.index, sim.state())
        waiting.append(frame)
        while cameras.pending > cameras.in_flight:
            yield _with_images(waiting.popleft(), cameras)
    while waiting:
        yield _with_images(waiting.popleft(), cameras)


def _with_images(frame: SimFrame, cameras: CameraProcesses) -> SimFrame:
    index, images = cameras.collect_images()
    if index != frame.index:
        raise SceneError(f'camera processes gave frame {index}, expected {frame.index}')
    return replace(frame, buffers=images)


__all__ = ['CameraProcesses', 'live_frames', 'OUTPUTS', 'SharedImageRing', 'StereoImages',
           'WORKER_LP_THREADS']
