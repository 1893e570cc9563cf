"""playback core without ROS: schedule, pacer, lateness, prefetch, native frame source."""

from __future__ import annotations

from pathlib import Path
import struct
from test.helpers import make_native_sequence  # (flake8 files test/ as stdlib)
import threading
import time

import numpy as np
import pytest

from vslam_weather_ros.errors import ParameterError, SequenceError
from vslam_weather_ros.frames import body_ned_to_base_flu
from vslam_weather_ros.playback import (CameraInfoPayload, LatenessStats, NativeFrameSource,
                                        open_source, Pacer, PlaybackOptions, Prefetcher,
                                        Schedule)
from vslam_weather_ros.playback.gate import SubscriberGate
from vslam_weather_ros.playback.source import detect_kind
import yaml

MS = 1_000_000
# Jittered capture times like the dataset's (not exactly 30 ms apart), 1 s epoch.
STAMPS = [1_000 * MS + i * 30 * MS + (i % 3) * 17 for i in range(10)]


def _offsets(schedule: Schedule, n: int | None = None) -> list[int]:
    out = []
    for slot in schedule:
        out.append(slot.offset_ns)
        if n is not None and len(out) == n:
            break
    return out


# ---------------------------------------------------------------------------------- schedule

def test_recorded_schedule_scaled_by_rate() -> None:
    one = Schedule(STAMPS, PlaybackOptions(rate=1.0))
    assert len(one) == 10 and list(one.indices) == list(range(10))
    assert _offsets(one) == [s - STAMPS[0] for s in STAMPS]  # the jitter is kept, not 30 Hz
    assert [s.stamp_ns for s in one] == STAMPS
    double = Schedule(STAMPS, PlaybackOptions(rate=2.0))
    assert _offsets(double) == [round((s - STAMPS[0]) / 2) for s in STAMPS]
    assert double.duration_ns == round((STAMPS[-1] - STAMPS[0] + 30 * MS + 17) / 2)
    assert _offsets(Schedule(STAMPS, PlaybackOptions(rate=0))) == [0] * 10


def test_start_and_duration_select_a_half_open_window() -> None:
    sched = Schedule(STAMPS, PlaybackOptions(start_s=0.06, duration_s=0.09))
    # frame 2 is at 60 ms + 34 ns (inside), frame 5 at 150 ms + 34 ns (past the end)
    assert list(sched.indices) == [2, 3, 4]
    assert next(iter(sched)).offset_ns == 0  # the window starts playing at once
    assert Schedule(STAMPS, PlaybackOptions(start_s=0.25)).indices == range(9, 10)


def test_loop_keeps_stamps_increasing_by_one_lap() -> None:
    sched = Schedule(STAMPS, PlaybackOptions(loop=True, start_s=0.03, duration_s=0.06))
    slots = [s for _, s in zip(range(5), sched)]
    assert [s.index for s in slots] == [1, 2, 1, 2, 1]
    assert [s.lap for s in slots] == [0, 0, 1, 1, 2]
    lap = (STAMPS[2] - STAMPS[1]) + sched.frame_step_ns
    assert sched.lap_ns == lap and sched.frame_step_ns == 30 * MS + 17  # median step
    assert slots[2].stamp_ns == STAMPS[1] + lap
    assert slots[4].offset_ns == 2 * lap
    assert np.all(np.diff([s.stamp_ns for s in slots]) > 0)


@pytest.mark.parametrize('kwargs, match', [
    ({'rate': -1.0}, 'rate: -1.0 must be a finite number >= 0'),
    ({'rate': float('nan')}, 'rate'),
    ({'start_s': -0.5}, 'start'),
    ({'duration_s': float('inf')}, 'duration'),
])
def test_bad_options(kwargs: dict, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        PlaybackOptions(**kwargs)


def test_empty_window_and_bad_stamps() -> None:
    with pytest.raises(ParameterError, match=r'select no frame; the sequence spans 0.270 s'):
        Schedule(STAMPS, PlaybackOptions(start_s=5.0))
    with pytest.raises(ParameterError, match='increase strictly'):
        Schedule([3, 2, 5])
    with pytest.raises(ParameterError, match='without frames'):
        Schedule([])


# ------------------------------------------------------------------------------------ pacer

def test_pacer_pause_resume_and_step() -> None:
    sched = Schedule(STAMPS)
    slots = list(sched)
    pacer = Pacer(1_000)
    assert pacer.deadline_ns(slots[3]) == 1_000 + slots[3].offset_ns
    assert pacer.pause(2_000) and not pacer.pause(2_500) and pacer.paused
    assert pacer.resume(7_000) and not pacer.resume(8_000)
    # 5 us paused: every later deadline moves by exactly that.
    assert pacer.deadline_ns(slots[3]) == 6_000 + slots[3].offset_ns
    pacer.pause(10_000)
    pacer.stepped(slots[5], 20_000)  # frame 5 published by hand at t = 20 us
    pacer.resume(50_000)  # 30 us later: frame 6 keeps its spacing to frame 5
    assert pacer.deadline_ns(slots[6]) == 50_000 + slots[6].offset_ns - slots[5].offset_ns
    started = Pacer(0, paused=True)
    started.rebase(slots[2], 100)
    assert started.paused and started.deadline_ns(slots[2]) == 100


def test_lateness_percentiles() -> None:
    stats = LatenessStats()
    assert str(stats.summary()) == 'no paced frames'
    for late_us in [*range(1, 100), 10_000]:
        stats.add(late_us * 1_000)
    stats.add(-5_000)  # early counts as on time
    summary = stats.summary()
    assert summary.count == 101 and summary.max_ms == 10.0
    assert summary.p50_ms == pytest.approx(0.050)
    assert summary.p99_ms == pytest.approx(0.099)  # the one outlier is not the p99
    assert 'p50 0.05 ms' in str(summary)


# --------------------------------------------------------------------------------- prefetch

def test_prefetch_keeps_order_and_runs_ahead_in_parallel() -> None:
    active, peak = [0], [0]
    lock = threading.Lock()

    def load(i: int) -> int:
        with lock:
            active[0] += 1
            peak[0] = max(peak[0], active[0])
        time.sleep(0.02 if i % 2 else 0.005)  # uneven: later items may finish first
        with lock:
            active[0] -= 1
        return i * i

    with Prefetcher(load, range(12), workers=3, ahead=6) as pre:
        assert pre.wait_ready(6, timeout_s=10.0) == 6 and pre.ready == 6  # the pre-roll
        out = list(pre)
    assert out == [(i, i * i) for i in range(12)]
    assert peak[0] >= 2


def test_prefetch_bounds_an_endless_input_and_surfaces_errors_in_order() -> None:
    seen = []

    def load(i: int) -> int:
        seen.append(i)
        if i == 3:
            raise SequenceError('frame 3 is corrupt')
        return i

    def endless():  # noqa: ANN202
        i = 0
        while True:
            yield i
            i += 1

    pre = Prefetcher(load, endless(), workers=1, ahead=2)
    assert [next(pre) for _ in range(3)] == [(0, 0), (1, 1), (2, 2)]
    with pytest.raises(SequenceError, match='frame 3 is corrupt'):
        next(pre)
    assert max(seen) <= 5  # never ran away on the endless input
    with pytest.raises(StopIteration):
        next(pre)
    with pytest.raises(ParameterError, match='workers'):
        Prefetcher(load, [], workers=0)


# ----------------------------------------------------------------------------- frame source

def test_native_source_yields_images_intrinsics_and_rep103_pose(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=3, width=64, height=48)
    source = open_source(path)
    assert isinstance(source, NativeFrameSource) and detect_kind(path) == 'native'
    assert len(source.stamps_ns) == 3 and source.rig.width == 64
    assert [c.topic for c in source.channels] == [
        '/stereo/left/image_raw', '/stereo/right/image_raw', '/stereo/left/camera_info',
        '/stereo/right/camera_info', '/ground_truth/odom']
    frame = source.load(2)
    items = dict(frame.items)
    assert frame.stamp_ns == source.stamps_ns[2]
    from vslam_weather_ros.formats.native import open_sequence

    seq = open_sequence(path)
    left, right = seq.read_images(2)
    np.testing.assert_array_equal(items[0], left)
    np.testing.assert_array_equal(items[1], right)
    assert items[3] == CameraInfoPayload(source.rig, 'right')
    expected = body_ned_to_base_flu(seq.records[2].T_ned_body)
    np.testing.assert_allclose(items[4].position, expected.position)
    assert items[4].position[1] == pytest.approx(-0.02)  # NED y 0.02 -> FLU y -0.02


def test_native_source_without_yaml_scales_the_paper_rig(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2, width=80, height=60)
    (path / 'sequence.yaml').unlink()
    rig = open_source(path).rig
    assert (rig.width, rig.height, rig.fx, rig.cx, rig.baseline_m) == (80, 60, 40, 40, 0.52)


def test_native_source_refuses_a_rig_that_contradicts_the_images(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2, width=64, height=48)
    meta = yaml.safe_load((path / 'sequence.yaml').read_text())
    meta['camera'].update(width=800, height=600)
    (path / 'sequence.yaml').write_text(yaml.safe_dump(meta))
    with pytest.raises(SequenceError, match=r'image is 64x48 but sequence.yaml declares 800x600'):
        open_source(path)


def test_detect_kind_explains_what_is_there(tmp_path: Path) -> None:
    (tmp_path / 'notes.txt').write_text('x')
    with pytest.raises(SequenceError, match=r'neither a native sequence .* contains: notes.txt'):
        detect_kind(tmp_path)
    with pytest.raises(SequenceError, match='no such sequence folder'):
        open_source(tmp_path / 'absent')
    with pytest.raises(SequenceError, match="unknown sequence kind 'tape'"):
        open_source(tmp_path, 'tape')


# ------------------------------------------------------------------------- subscriber gate

def test_gate_waits_for_counts_then_a_quiet_settle_window() -> None:
    gate = SubscriberGate(1, settle_ns=500)
    assert not gate.update([0, 0, 0], 0)
    assert not gate.update([1, 0, 0], 100)       # left matched: the clock starts at 100
    assert not gate.update([1, 0, 0], 550)       # 450 ns quiet: not yet
    assert not gate.update([1, 1, 0], 580)       # right appears inside the window: restart
    assert not gate.update([1, 1, 0], 1000)
    assert gate.update([1, 1, 0], 1080)          # 500 ns without a change
    assert 'b 1' in gate.describe(['a', 'b', 'c'])


def test_gate_needs_n_on_every_subscribed_topic_and_ignores_unwanted_ones() -> None:
    gate = SubscriberGate(2, settle_ns=0)
    assert not gate.update([2, 1, 0], 0)          # one subscribed topic has only 1 of 2
    assert gate.update([2, 2, 0], 1)              # odometry nobody takes does not hold it
    assert not gate.update([2, 2, 1], 2)          # a third reader on odometry: it needs 2 too
    assert not SubscriberGate(1, 0).update([0, 0], 10**12)   # nobody at all never opens
    assert SubscriberGate(0).update([0], 0)       # N = 0: no waiting


# ------------------------------------------------------------------- bag source: pread path

def test_bag_source_pread_path_serves_what_rosbags_reads(tmp_path: Path) -> None:
    """Byte ranges from the MCAP indexes == the rosbags reader, frame by frame; zstd falls back."""
    from vslam_weather_ros.export import export, open_source as open_export
    from vslam_weather_ros.formats.bag import BagOptions
    from vslam_weather_ros.playback.bag_source import BagFrameSource

    seq = make_native_sequence(tmp_path / 'seq', frames=4, width=160, height=120)
    plain, packed = tmp_path / 'plain_bag', tmp_path / 'zstd_bag'
    export(open_export(seq), 'mcap', plain)
    export(open_export(seq), 'mcap', packed, bag_options=BagOptions(compression='zstd'))
    by_reader = []
    for path in (plain, next(plain.glob('*.mcap'))):   # rosbag2 folder and bare .mcap
        source = BagFrameSource(path)
        try:
            assert source._plan is not None, 'uncompressed MCAP should be read with pread'
            frames = [source.load(i) for i in range(len(source))]
            by_reader = [source._load_via_reader(i) for i in range(len(source))]
        finally:
            source.close()
        assert frames == by_reader
        # every per-frame topic in each frame; a latched /tf_static (export writes it where
        # tf2_msgs exists) only once, with the first frame
        latched = sum(ch.transient_local for ch in source.channels)
        per_frame = len(source.channels) - latched
        assert [len(f.items) for f in frames] == [per_frame + latched] + [per_frame] * 3
    source = BagFrameSource(packed)
    try:
        assert source._plan is None  # compressed chunks: the ordinary reader
        assert [source.load(i) for i in range(len(source))] == by_reader
    finally:
        source.close()
    with pytest.raises(SequenceError, match='closed'):
        closed = BagFrameSource(plain)
        closed.close()
        closed.load(0)


# ------------------------------------------------------------------------ fast PNG decoding

def test_fast_png_path_matches_opencv_and_steps_aside_for_other_pngs(tmp_path: Path) -> None:
    import cv2

    from vslam_weather_ros.formats.native import read_png_rgb
    from vslam_weather_ros.playback.png_decode import decode_rgb8

    seq = make_native_sequence(tmp_path / 'seq', frames=3, width=160, height=120)
    source = NativeFrameSource(seq)
    records = source.sequence.records
    for i in range(3):
        frame = source.load(i)
        assert np.array_equal(frame.items[0][1], read_png_rgb(records[i].left_path))
        assert np.array_equal(frame.items[1][1], read_png_rgb(records[i].right_path))
    assert source._fast_png, "our writer's PNGs should take the fast path"
    data = records[0].left_path.read_bytes()
    assert decode_rgb8(data[:len(data) // 2]) is None          # truncated: OpenCV's turn
    huge = bytearray(data)
    huge[16:24] = struct.pack('>II', 60000, 60000)  # IHDR width, height: 10 GB of pixels
    assert decode_rgb8(bytes(huge)) is None                     # refused before allocating
    rgb = np.random.default_rng(3).integers(0, 256, (40, 50, 3), dtype=np.uint8)
    grey_png = cv2.imencode('.png', rgb[..., 0])[1].tobytes()
    assert decode_rgb8(grey_png) is None                        # not RGB8
    for strategy in (cv2.IMWRITE_PNG_STRATEGY_DEFAULT, cv2.IMWRITE_PNG_STRATEGY_FILTERED):
        png = cv2.imencode('.png', rgb[..., ::-1], [cv2.IMWRITE_PNG_STRATEGY, strategy])[1]
        got = decode_rgb8(png.tobytes())                        # libpng's adaptive filters
        assert got is None or np.array_equal(got, rgb)
    other = tmp_path / 'opencv_written'
    (other / 'images').mkdir(parents=True)
    for name in ('airsim_rec.txt', 'sequence.yaml', 'camera_info.csv'):
        if (seq / name).exists():
            (other / name).write_bytes((seq / name).read_bytes())
    for rec in records:
        for path in (rec.left_path, rec.right_path):
            rng = np.random.default_rng(len(path.name))
            grey = rng.integers(0, 256, (120, 160), dtype=np.uint8)
            cv2.imwrite(str(other / 'images' / path.name), grey)  # colour type 0
    mixed = NativeFrameSource(other)
    first = mixed.load(0)
    assert np.array_equal(first.items[0][1],
                          read_png_rgb(other / 'images' / records[0].left_path.name))
    assert not mixed._fast_png  # not our layout: OpenCV from the first image on, not retried
