"""Small factories shared by the tests (not fixtures: plain functions are easier to read)."""

from __future__ import annotations

import os
from pathlib import Path


def installed_executable(name: str) -> Path:
    """The executable ``ros2 run vslam_weather_ros <name>`` would start, via the ament index."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix('vslam_weather_ros')) / 'lib' / 'vslam_weather_ros' / name
    assert path.is_file() and os.access(path, os.X_OK), f'{path} is not an installed executable'
    return path


def sequence_files(root: Path) -> dict[str, bytes]:
    """Every data file of a sequence folder: all but ``sequence.yaml`` (provenance, not data)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob('*'))
            if p.is_file() and p.name != 'sequence.yaml'}


def differing_files(a: Path, b: Path) -> list[str]:
    """Files of two sequence folders that differ, each saying whether its pixels differ too.

    Why not ``assert files(a) == files(b)``: its diff of PNG bytes buries the test's name in CI,
    and the question a failure asks is whether the renderer or only the compressor differed.
    """
    import cv2
    import numpy as np

    left, right = sequence_files(a), sequence_files(b)
    out = [f'{name}: only in one' for name in sorted(set(left) ^ set(right))]
    for name in sorted(set(left) & set(right)):
        if left[name] == right[name]:
            continue
        why = 'bytes differ'
        if name.endswith('.png'):
            pixels = [cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
                      for data in (left[name], right[name])]
            why += (', pixels too' if not np.array_equal(*pixels) else
                    ', pixels equal (the compressor, not the renderer)')
        out.append(f'{name}: {why}')
    return out


def textured_image(height: int, width: int, seed: int):  # -> np.ndarray (uint8 HxWx3)
    """Deterministic RGB noise: every pixel distinct enough that a lossy step would show."""
    import numpy as np

    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def make_native_sequence(path: Path, *, frames: int = 5, width: int = 64, height: int = 48,
                         seed: int = 0, rate_hz: float = 30.0,
                         epoch_ns: int = 1_700_000_000_000_000_000,
                         sequence_id: str = 'test_seq', write_depth: bool = False) -> Path:
    """A small native sequence written by the real writer: straight drive along +x (NED)."""
    import numpy as np

    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.formats.native import SequenceMeta, SequenceWriter
    from vslam_weather_ros.frames import Pose

    rig = StereoRig.paper(width, height)
    meta = SequenceMeta(sequence_id=sequence_id, world='urban', seed=seed, rig=rig,
                        rate_hz=rate_hz, epoch_ns=epoch_ns)
    step_ns = int(round(1e9 / rate_hz))
    yaw = 0.1
    with SequenceWriter(path, meta=meta, write_depth=write_depth) as writer:
        for i in range(frames):
            pose = Pose(np.array([0.5 * i, 0.01 * i, -0.02 * i]),
                        np.array([np.cos(yaw * i / 2), 0.0, 0.0, np.sin(yaw * i / 2)]))
            depth = np.full((height, width), 5.0 + i, np.float32) if write_depth else None
            writer.write(epoch_ns + i * step_ns + (i % 3), textured_image(height, width, 2 * i),
                         textured_image(height, width, 2 * i + 1), pose, depth, depth)
    return path


class GroundWorld:
    """A stand-in for ``sim.world.WorldSpec``: a bare ground (plane or heightfield) to drive on."""

    def __init__(self, name: str, spec: 'object', height_fn: 'object', extent_m: float) -> None:
        self.name, self.spec, self.extent_m, self._height_fn = name, spec, extent_m, height_fn

    def ground_height(self, x_ned: float, y_ned: float) -> float:
        return float(self._height_fn(x_ned, -y_ned))


def flat_world(world: str, *, seed: int = 0, weather: 'object' = None) -> GroundWorld:
    """``build_world``-compatible: an infinite-looking plane at z = 0, nothing else."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[600, 600, 1])
    return GroundWorld(world, spec, lambda x, y: 0.0, 1200.0)


def hills_world(world: str, *, seed: int = 0, weather: 'object' = None,
                amplitude_m: float = 8.0, half_m: float = 300.0, n: int = 257) -> GroundWorld:
    """``build_world``-compatible: a smooth heightfield (+-amplitude) the route runs over."""
    import mujoco
    import numpy as np

    def height(x: 'np.ndarray', y: 'np.ndarray') -> 'np.ndarray':
        return amplitude_m * (np.sin(np.asarray(x) / 40.0) * np.cos(np.asarray(y) / 55.0) + 1.0)

    spec = mujoco.MjSpec()
    xs = np.linspace(-half_m, half_m, n)
    grid_x, grid_y = np.meshgrid(xs, xs)  # rows run along y, columns along x
    heights = height(grid_x, grid_y)
    top = float(heights.max())
    spec.add_hfield(name='hills', nrow=n, ncol=n, size=[half_m, half_m, top, 1.0],
                    userdata=(heights / top).ravel().tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname='hills')
    return GroundWorld(world, spec, lambda x, y: float(height(x, y)), 2 * half_m)


def play_when_subscribed(args: list, env: dict, node: 'object', topics: 'object',
                         timeout: float = 60.0) -> str:
    """Run the installed player paused; resume once ``topics`` have a publisher and subscriber.

    A publisher sees a new subscription slightly before that subscription has matched the
    publisher (discovery is two-sided), so frames sent at once after ``--wait-for-subscribers``
    can be lost on the last-subscribed topic; resuming after a settle time avoids the race.
    ``node`` is an rclpy node of the caller (graph queries and the ``~/resume`` call).
    Returns the player's stdout + stderr; asserts exit code 0.
    """
    import subprocess
    import time

    import rclpy
    from std_srvs.srv import Trigger

    proc = subprocess.Popen([str(installed_executable('player')), *args, '--start-paused'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + timeout
        while not all(node.count_subscribers(t) >= 1 and node.count_publishers(t) >= 1
                      for t in topics):
            assert time.monotonic() < end and proc.poll() is None, 'no subscriber matched'
            time.sleep(0.05)
        time.sleep(0.5)
        client = node.create_client(Trigger, '/player/resume')
        assert client.wait_for_service(timeout_sec=20)
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=20)
        assert future.result() is not None and future.result().success
        node.destroy_client(client)
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return out + err


def running(name: str, args: list, env: dict) -> 'object':
    """Context manager: the installed executable ``name`` as a subprocess (text pipes).

    Killed (by its own pid) and reaped on exit if still running, so a failing test never leaves
    a node behind.  ``proc.communicate()`` inside the block collects the output.
    """
    import contextlib
    import subprocess

    @contextlib.contextmanager
    def _run():  # noqa: ANN202
        proc = subprocess.Popen([str(installed_executable(name)), *args], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate(timeout=10)
    return _run()


def check_complete_bag(bag: Path, written: int | None = None) -> dict[str, int]:
    """A finished rosbag2 MCAP: metadata.yaml, footer + summary, counts that agree."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, f'{bag}: no summary'
        counted = sum(1 for _ in reader.iter_messages())
    assert counted == summary.statistics.message_count == meta['message_count']
    per_topic: dict[str, int] = {}
    with AnyReader([bag]) as rosbags:
        for connection, _, _ in rosbags.messages():
            per_topic[connection.topic] = per_topic.get(connection.topic, 0) + 1
    assert sum(per_topic.values()) == counted
    if written is not None:
        assert counted == written, (counted, written)
    return per_topic
