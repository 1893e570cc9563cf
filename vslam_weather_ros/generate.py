"""Offline generation: drive a route in the simulator and write a native sequence folder.

``generate_sequence`` is the library function behind ``ros2 run vslam_weather_ros generate``: it
builds a :class:`~vslam_weather_ros.sim.simulator.Simulator` for a sequence (world + weather),
and streams every capture into :class:`~vslam_weather_ros.formats.native.SequenceWriter`.
By default the simulator here only steps the physics; the left and the right camera are
rendered and PNG-encoded by two camera processes (:mod:`~vslam_weather_ros.sim.camera_workers`)
that replay its exact state, one per core, because a CPU rasteriser renders one view per
thread and the pair was the bottleneck (same bytes; up to 1.7x the frames/s measured on 2
cores, less when other jobs load them: see docs/simulation.md, Throughput).  Without them
(``camera_processes=False``, or injected worlds in tests) both cameras render here and the
writer encodes on threads.  The writer writes into a hidden ``.<name>.partial-*`` folder and
renames it at the end, so an interrupted run (Ctrl-C, a crash, a killed job) never leaves a
half sequence under the final name.

``generate_many`` runs a list of sequences, in parallel local processes (``jobs``), after taking
this machine's deterministic share of the list (``shard``), which is how the 36-sequence catalog
is spread over a SLURM array or a Kubernetes indexed Job (``docs/simulation.md``).
"""

from __future__ import annotations

from concurrent.futures import as_completed, ProcessPoolExecutor
import contextlib
from dataclasses import asdict, dataclass, field, replace
import functools
import multiprocessing
import os
from pathlib import Path
import signal
import threading
import time
from typing import Any, Callable, Sequence

from vslam_weather_ros import __version__
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import SequenceSpec
from vslam_weather_ros.errors import ParameterError, SequenceError, VslamWeatherError
from vslam_weather_ros.formats.native import SequenceMeta, SequenceWriter
from vslam_weather_ros.frames import Pose
from vslam_weather_ros.pipes import pipe_errors_not_fatal
from vslam_weather_ros.render_host import current_render_host
from vslam_weather_ros.sim.camera_workers import CameraProcesses
from vslam_weather_ros.sim.code_digest import weather_code_digest, world_code_digest
from vslam_weather_ros.sim.simulator import DEFAULT_EPOCH_NS, drive_route, SimConfig, Simulator
from vslam_weather_ros.weather import WeatherParams


#: llvmpipe threads when both cameras render in this process (LP_NUM_THREADS, if unset).
IN_PROCESS_LP_THREADS = 2


@dataclass(frozen=True)
class GenerationOptions:
    """How to generate (the same for every sequence of a batch).

    Attributes:
        seed: world/texture/particle seed; all weathers of a world share it so they share the
            scene, the route, the poses and the stamps.
        rig: resolution (intrinsics scale with it).
        rate_hz: captures per second of simulated time.
        epoch_ns: stamp of frame 0.
        max_frames: stop early (None: the whole route).
        overwrite: replace an existing sequence (only once the new one is complete).
        skip_existing: leave an existing sequence alone and report it as skipped.
        write_depth: also write ``depth/`` (uint16 PNG, millimetres).
        png_level: zlib level 0-9 of the RGB PNGs.
        workers: PNG encoder threads per sequence.
        camera_processes: render the left and right camera in two processes (one per core,
            :mod:`~vslam_weather_ros.sim.camera_workers`); same bytes as one process, up to
            1.7x the frames/s on 2 idle cores.  Ignored with an injected ``sim_factory``.
    """

    seed: int = 0
    rig: StereoRig = field(default_factory=StereoRig)
    rate_hz: float = 30.0
    epoch_ns: int = DEFAULT_EPOCH_NS
    max_frames: int | None = None
    overwrite: bool = False
    skip_existing: bool = False
    write_depth: bool = False
    png_level: int = 1
    workers: int = 2
    camera_processes: bool = True

    def sim_config(self, spec: SequenceSpec, *, render: bool = True) -> SimConfig:
        return SimConfig(world=spec.world, seed=self.seed, weather=spec.weather, rig=self.rig,
                         rate_hz=self.rate_hz, epoch_ns=self.epoch_ns,
                         max_frames=self.max_frames, render=render)


@dataclass(frozen=True)
class GenerationResult:
    """What one sequence run produced."""

    sequence_id: str
    path: Path
    frames: int
    seconds: float
    route_completed: bool
    route_length_m: float
    skipped: bool = False
    #: Of ``seconds``: world build, compile, settling and GL set-up before the first frame.
    setup_seconds: float = 0.0

    @property
    def fps(self) -> float:
        """Steady-state frames per second (set-up excluded), PNG writing included."""
        loop_s = self.seconds - self.setup_seconds
        return self.frames / loop_s if loop_s > 0 else 0.0


def _route_frame_count(config: SimConfig) -> int:
    """Frames of a whole route (physics only, ~2 s): the progress bar's total and ETA.

    Weather never changes physics, so one drive per (world, seed, rate) serves every weather.
    """
    return _cached_frame_count(replace(config, weather=WeatherParams(), render=False,
                                       max_frames=None))


@functools.lru_cache(maxsize=8)
def _cached_frame_count(config: SimConfig) -> int:
    return drive_route(config).frame_count


def _meta(spec: SequenceSpec, options: GenerationOptions, sim: Simulator) -> SequenceMeta:
    return SequenceMeta(
        sequence_id=spec.id, world=spec.world, weather=spec.weather, seed=options.seed,
        rig=options.rig, rate_hz=options.rate_hz, epoch_ns=options.epoch_ns,
        software_version=__version__, world_code=world_code_digest(),
        weather_code=weather_code_digest(spec.weather),
        render_host=current_render_host().as_dict(),
        extra={
            'catalog': {'family': spec.family, 'level': spec.level},
            'route': sim.route.as_dict(),
            'vehicle': asdict(sim.car.params),
            'physics': {'timestep_s': float(sim.model.opt.timestep),
                        'steps_per_frame': sim.steps_per_frame,
                        'settle_s': sim.config.settle_s,
                        'qw_mode': sim.controller.qw_mode},
            'generator': {'png_level': options.png_level, 'max_frames': options.max_frames},
        })


def _route_summary(sim: Simulator, length_m: float, frames: int) -> dict[str, Any]:
    return {**sim.route.as_dict(), 'length_m': round(length_m, 3), 'frames': frames,
            'completed': sim.controller.finished,
            'step_ends': [{'step': e.step + 1, 'time_s': round(e.time_s, 4),
                           'value': round(e.value, 6),
                           'position_ned': [round(v, 4) for v in e.position_ned]}
                          for e in sim.events]}


def generate_sequence(spec: SequenceSpec, out_dir: str | os.PathLike[str],
                      options: GenerationOptions | None = None, *, progress: bool = True,
                      progress_position: int | None = None,
                      sim_factory: Callable[..., Simulator] = Simulator) -> GenerationResult:
    """Generate one sequence into ``out_dir / spec.id``.

    Args:
        spec: what to drive (world) and render (weather); from ``catalog``.
        out_dir: parent folder (the data root by default in the CLI).
        options: seed, resolution, limits, overwrite policy.
        progress: show a tqdm bar (frames, fps, ETA) on stderr.
        progress_position: bar row when several run in parallel.
        sim_factory: builds the simulator from a :class:`SimConfig` (tests inject worlds).

    Raises:
        SequenceError: the output exists (without ``overwrite``) or cannot be written.
        SceneError: the world cannot be built or the car cannot finish the route.
    """
    opts = options or GenerationOptions()
    path = Path(out_dir) / spec.id
    if path.exists() and not opts.overwrite:
        if opts.skip_existing:
            return GenerationResult(spec.id, path, 0, 0.0, False, 0.0, skipped=True)
        raise SequenceError(f'{path} already exists; refusing to overwrite '
                            '(pass --overwrite or --skip-existing)')
    config = opts.sim_config(spec)
    total = opts.max_frames if opts.max_frames is not None else None
    if total is None and progress and sim_factory is Simulator:
        total = _route_frame_count(config)
    parallel = opts.camera_processes and sim_factory is Simulator
    if not parallel:
        # llvmpipe reads it when the first GL context is made: 2 threads share the fragment
        # work, the encoder threads take what is left (docs/simulation.md, Throughput).
        os.environ.setdefault('LP_NUM_THREADS', str(IN_PROCESS_LP_THREADS))
    from tqdm import tqdm

    start = time.perf_counter()
    length_m = 0.0
    previous = None
    with contextlib.ExitStack() as stack:
        cameras = (stack.enter_context(CameraProcesses(
            config, png_level=opts.png_level, write_depth=opts.write_depth))
            if parallel else None)
        sim = stack.enter_context(sim_factory(replace(config, render=not parallel)))
        writer = stack.enter_context(SequenceWriter(
            path, meta=_meta(spec, opts, sim), overwrite=opts.overwrite,
            png_level=opts.png_level, write_depth=opts.write_depth, workers=opts.workers))
        bar = stack.enter_context(tqdm(
            total=total, unit='frame', desc=spec.id, disable=not progress,
            position=progress_position, leave=progress_position is None, dynamic_ncols=True))
        setup_s = time.perf_counter() - start
        poses: dict[int, tuple[int, Pose]] = {}

        def store(index: int, left: bytes, right: bytes, left_depth: bytes | None,
                  right_depth: bytes | None) -> None:
            stamp_ns, pose = poses.pop(index)
            writer.write_encoded(stamp_ns, left, right, pose, left_depth, right_depth)
            bar.update(1)

        for frame in sim:
            if cameras is not None:
                poses[frame.index] = (frame.stamp_ns, frame.T_ned_body)
                cameras.submit(frame.index, sim.state())
                while cameras.pending > cameras.in_flight:
                    store(*cameras.collect())
            else:
                buf = frame.buffers
                writer.write(frame.stamp_ns, buf.left_rgb, buf.right_rgb, frame.T_ned_body,
                             buf.left_depth_m if opts.write_depth else None,
                             buf.right_depth_m if opts.write_depth else None)
                bar.update(1)
            position = frame.T_ned_body.position
            if previous is not None:
                length_m += float(((position - previous) ** 2).sum() ** 0.5)
            previous = position
        while cameras is not None and cameras.pending:
            store(*cameras.collect())
        frames = writer.frame_count
        writer.meta = replace(writer.meta, extra={**writer.meta.extra,
                                                  'route': _route_summary(sim, length_m, frames)})
    seconds = time.perf_counter() - start
    return GenerationResult(spec.id, path, frames, seconds, sim.controller.finished, length_m,
                            setup_seconds=setup_s)


def parse_shard(text: str) -> tuple[int, int]:
    """``K/N`` -> (K, N) with 0 <= K < N (K is 0-based, like SLURM and Kubernetes indices)."""
    k_text, sep, n_text = str(text).partition('/')
    try:
        k, n = int(k_text), int(n_text)
    except ValueError:
        k = n = -1
    if not sep or n < 1 or not 0 <= k < n:
        raise ParameterError(f'--shard {text!r} must be K/N with 0 <= K < N (K is 0-based), '
                             'e.g. --shard 0/4')
    return k, n


def shard_specs(specs: Sequence[SequenceSpec], shard: tuple[int, int] | None
                ) -> list[SequenceSpec]:
    """This shard's share: every N-th id from K, in list order (same list -> same split)."""
    if shard is None:
        return list(specs)
    k, n = shard
    return [spec for i, spec in enumerate(specs) if i % n == k]


#: The signals that stop a run: Ctrl-C (the whole process group) and SIGTERM (SLURM, Kubernetes,
#: ``kill``; the parent passes it on to its pool workers).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


_interrupted = False


def _raise_interrupt(signum: int, frame: object) -> None:
    # Once: the clean-up that follows (removing the temp folder, stopping the pool) must not
    # be cut short by the next signal, e.g. the group's Ctrl-C followed by the parent's
    # SIGTERM to its workers, or the pool's own terminate() of a broken pool.  Later signals
    # return here instead of switching to SIG_IGN: a signal already pending when the
    # disposition changes makes CPython raise "OSError: Signal 15 ignored due to race
    # condition" wherever the main thread happens to be.
    global _interrupted
    if _interrupted:
        return
    _interrupted = True
    raise KeyboardInterrupt


def sigterm_as_interrupt() -> dict[int, Any]:
    """Make SIGTERM unwind like Ctrl-C, once; returns the handlers to restore ({} off main).

    A SLURM/Kubernetes cancel or a plain ``kill`` then removes the writer's temp folder
    instead of leaving it behind; pool workers install it too (see :func:`generate_many`).
    The first SIGINT or SIGTERM raises KeyboardInterrupt and later ones are absorbed, so a
    second one cannot interrupt the clean-up half-way (a half-removed temp folder).
    """
    global _interrupted
    if threading.current_thread() is not threading.main_thread():
        return {}
    _interrupted = False
    return {sig: signal.signal(sig, _raise_interrupt) for sig in STOP_SIGNALS}


def _init_worker() -> None:
    """Pool worker set-up: interrupts as in the parent, and no named semaphore for tqdm.

    An interrupted worker leaves by ``os._exit`` (see :func:`_worker`), which skips the
    finalizers that unlink tqdm's default write lock, a multiprocessing RLock (a named
    semaphore): the resource tracker then warned about "leaked semaphore objects".  A thread
    lock does the same job here, since spawned workers never shared that lock anyway.
    """
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())
    sigterm_as_interrupt()


def _worker(spec: SequenceSpec, out_dir: str, options: GenerationOptions, progress: bool,
            position: int) -> GenerationResult:
    try:
        return generate_sequence(spec, out_dir, options, progress=progress,
                                 progress_position=position)
    except KeyboardInterrupt:
        # The writer has dropped its temp folder on the way out; leave now, or the pool would
        # hand this worker the next queued sequence and finish it unreported.
        os._exit(130)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Interrupted: cancel what is queued, stop the running workers, and wait for the teardown.

    Ctrl-C reaches the workers by the process group, SIGTERM only us: pass SIGTERM on, so
    running sequences drop their temp folders now instead of finishing unreported.  Then join
    the pool's manager thread (``shutdown(wait=True)``): a ``wait=False`` shutdown forgot the
    thread, which went on writing to the dead workers' pipes while the interpreter exited.
    """
    workers = list((getattr(pool, '_processes', None) or {}).values())
    for proc in workers:
        if proc.is_alive():
            proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
    for proc in workers:
        proc.join()


@dataclass(frozen=True)
class BatchOutcome:
    results: tuple[GenerationResult, ...]
    failures: tuple[tuple[str, str], ...]  # (sequence id, one-line reason)


def generate_many(specs: Sequence[SequenceSpec], out_dir: str | os.PathLike[str],
                  options: GenerationOptions | None = None, *, jobs: int = 1,
                  progress: bool = True,
                  on_result: Callable[[GenerationResult], None] | None = None,
                  on_failure: Callable[[str, str], None] | None = None) -> BatchOutcome:
    """Generate several sequences; ``jobs`` > 1 runs them in separate processes.

    A failing sequence (e.g. one that already exists) is reported and the others go on; the
    caller turns failures into the exit code.  Each process renders with its own OpenGL
    context; on a 2-core machine ``jobs=1`` is already CPU-bound (renderer + encoder threads).
    """
    opts = options or GenerationOptions()
    if jobs < 1:
        raise ParameterError(f'--jobs {jobs} must be >= 1')
    results: list[GenerationResult] = []
    failures: list[tuple[str, str]] = []

    def done(result: GenerationResult) -> None:
        results.append(result)
        if on_result:
            on_result(result)

    def failed(seq_id: str, err: BaseException) -> None:
        failures.append((seq_id, str(err)))
        if on_failure:
            on_failure(seq_id, str(err))

    if jobs == 1 or len(specs) <= 1:
        for spec in specs:
            try:
                done(generate_sequence(spec, out_dir, opts, progress=progress))
            except VslamWeatherError as err:
                failed(spec.id, err)
        return BatchOutcome(tuple(results), tuple(failures))
    # Sequences in parallel already fill the cores: each renders its cameras in-process.
    opts = replace(opts, camera_processes=False)
    # spawn: a fresh interpreter per worker, no GL/EGL state inherited from the parent.
    context = multiprocessing.get_context('spawn')
    with pipe_errors_not_fatal(), ProcessPoolExecutor(
            max_workers=min(jobs, len(specs)), mp_context=context,
            initializer=_init_worker) as pool:
        futures = {pool.submit(_worker, spec, str(out_dir), opts, progress, i % jobs): spec
                   for i, spec in enumerate(specs)}
        try:
            for fut in as_completed(futures):
                spec = futures[fut]
                try:
                    done(fut.result())
                except VslamWeatherError as err:
                    failed(spec.id, err)
        except KeyboardInterrupt:
            _stop_pool(pool)
            raise
    order = {spec.id: i for i, spec in enumerate(specs)}
    results.sort(key=lambda r: order[r.sequence_id])
    return BatchOutcome(tuple(results), tuple(failures))


__all__ = ['BatchOutcome', 'GenerationOptions', 'GenerationResult',
           'generate_many', 'generate_sequence', 'parse_shard', 'shard_specs']
