"""Conversions between the native format, rosbag2 MCAP, EuRoC folders and TUM trajectories.

Core (no rclpy): every conversion reads an :class:`ExportSource` (a native folder or a bag,
decoded into stereo frames) and writes one target under a temporary name that is renamed into
place at the end, so an interrupted export never leaves a half output under the final name and
an existing output is never touched.

native -> MCAP writes exactly what the player publishes (same topics, header stamps, frame ids,
CameraInfo numbers and offered QoS; log time = header stamp): the ground truth also on ``/tf``,
the rig on ``/tf_static``.  The sequence description goes into the bag's ``custom_data`` so
MCAP -> native restores ``sequence.yaml``.
Poses go NED <-> FLU by sign flips only (no renormalisation), so the round trip is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import os
from pathlib import Path
import shutil
from typing import Callable, Iterator

import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ExportError, SequenceError, VslamWeatherError
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.formats import euroc, tum
from vslam_weather_ros.formats.native import (
    META_FILE, open_sequence, SequenceMeta, SequenceWriter)
from vslam_weather_ros.frames import (
    base_to_optical, Pose, quat_flu_to_ned, quat_ned_to_flu, vec_flu_to_ned, vec_ned_to_flu)
from vslam_weather_ros.recording.assembler import StereoAssembler, StereoFrame
from vslam_weather_ros.recording.stats import RecordingStats
from vslam_weather_ros.stamps import stamp_to_ns
from vslam_weather_ros.topics import FRAME_IDS, TOPICS
import yaml

META_KEY = 'vslam_weather_ros.sequence'

Progress = Callable[[int], None]


class Target(str, enum.Enum):
    MCAP = 'mcap'
    NATIVE = 'native'
    EUROC = 'euroc'
    TUM = 'tum'


def ned_to_map(T_ned_body: Pose) -> Pose:  # noqa: N803
    """The AirSim car pose -> ``T_map_base`` by exact sign flips (bit-reversible)."""
    return Pose(vec_ned_to_flu(T_ned_body.position), quat_ned_to_flu(T_ned_body.quat_wxyz))


def map_to_ned(T_map_base: Pose) -> Pose:  # noqa: N803
    return Pose(vec_flu_to_ned(T_map_base.position), quat_flu_to_ned(T_map_base.quat_wxyz))


# ------------------------------------------------------------------------------------ sources

@dataclass
class ExportSource:
    """Frames of a native folder or a bag, with the rig and description they came with."""

    path: Path
    kind: str  # 'native' | 'bag'
    meta: SequenceMeta
    count: int
    _frames: Callable[[], Iterator[StereoFrame]]
    png_paths: Callable[[int], tuple[Path, Path]] | None = None
    stats: RecordingStats | None = None

    @property
    def rig(self) -> StereoRig:
        return self.meta.rig

    def frames(self) -> Iterator[StereoFrame]:
        return self._frames()


def open_source(path: str | os.PathLike[str]) -> ExportSource:
    """A native folder (``airsim_rec.txt``) or a rosbag2 directory / ``.mcap`` file."""
    path = Path(path)
    if bagfmt.is_bag(path):
        return _bag_source(path)
    seq = open_sequence(path)
    meta = seq.meta or SequenceMeta(sequence_id=path.name, rig=seq.rig)

    def frames() -> Iterator[StereoFrame]:
        for i, rec in enumerate(seq.records):
            left, right = seq.read_images(i)
            yield StereoFrame(rec.stamp_ns, left, right, rec.T_ned_body)

    def pngs(i: int) -> tuple[Path, Path]:
        return seq.records[i].left_path, seq.records[i].right_path

    return ExportSource(path, 'native', meta, len(seq), frames, pngs)


def _bag_source(path: Path) -> ExportSource:
    with bagfmt.open_bag(path) as reader:
        topics = reader.topics
        for needed in (TOPICS.left_image, TOPICS.right_image, TOPICS.odom):
            if needed not in topics:
                raise SequenceError(f'bag {path} has no {needed} topic (has: '
                                    f'{", ".join(sorted(topics)) or "none"})')
        meta = bag_meta(reader)
        count = min(topics[TOPICS.left_image].count, topics[TOPICS.right_image].count)
    stats = RecordingStats()

    def frames() -> Iterator[StereoFrame]:
        assembler = StereoAssembler(stats)
        cams = {TOPICS.left_image: 'left', TOPICS.right_image: 'right'}
        with bagfmt.open_bag(path) as rd:
            for m in rd.messages([TOPICS.left_image, TOPICS.right_image, TOPICS.odom]):
                msg = bagfmt.deserialize(m.data, m.msgtype)
                stamp = stamp_to_ns(msg.header.stamp)
                if m.topic in cams:
                    out = assembler.add_image(cams[m.topic], stamp, bagfmt.image_rgb(msg))
                else:
                    out = assembler.add_pose(stamp, map_to_ned(bagfmt.odometry_pose(msg)))
                yield from out
        assembler.finish()

    return ExportSource(path, 'bag', meta, count, frames, None, stats)


def bag_meta(reader: bagfmt.BagReader) -> SequenceMeta:
    """The sequence description a bag carries (our exports), else one from its CameraInfo."""
    path = reader.path
    meta = _meta_from_custom(reader.custom_data, path)
    if meta is None:
        meta = SequenceMeta(sequence_id=path.name.removesuffix('.mcap').removesuffix('_bag'),
                            rig=_rig_from_bag(reader, path))
    return meta


def _meta_from_custom(custom: dict[str, str], path: Path) -> SequenceMeta | None:
    text = custom.get(META_KEY)
    if not text:
        return None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise SequenceError(f'bag {path}: custom_data {META_KEY} is not YAML: {err}') from err
    if not isinstance(data, dict):
        raise SequenceError(f'bag {path}: custom_data {META_KEY} is not a mapping')
    return SequenceMeta.from_yaml_dict(data, path / META_FILE)


def _rig_from_bag(reader: bagfmt.BagReader, path: Path) -> StereoRig:
    infos = {}
    for m in reader.messages([TOPICS.left_info, TOPICS.right_info]):
        infos.setdefault(m.topic, bagfmt.deserialize(m.data, m.msgtype))
        if len(infos) == 2:
            return bagfmt.rig_from_camera_info(infos[TOPICS.left_info],
                                               infos[TOPICS.right_info])
    for m in reader.messages([TOPICS.left_image]):
        msg = bagfmt.deserialize(m.data, m.msgtype)
        return StereoRig.paper(int(msg.width), int(msg.height))
    raise SequenceError(f'bag {path} has no images')


# ------------------------------------------------------------------------------------ targets

def default_output(source: ExportSource, target: Target, out_dir: Path) -> Path:
    """``<id>_bag`` (what ``--seq`` finds), ``<id>``, ``<id>_euroc``, ``<id>.tum.txt``."""
    sid = source.meta.sequence_id or source.path.name
    name = {Target.MCAP: f'{sid}_bag', Target.NATIVE: sid, Target.EUROC: f'{sid}_euroc',
            Target.TUM: f'{sid}.tum.txt'}[target]
    return out_dir / name


@dataclass(frozen=True)
class ExportResult:
    target: Target
    path: Path
    frames: int
    messages: int = 0
    dropped: int = 0


def export(source: ExportSource, target: Target | str, out: str | os.PathLike[str], *,
           bag_options: bagfmt.BagOptions = bagfmt.BagOptions(flush_interval_s=0.0),
           qos_reliability: str = 'reliable', qos_depth: int = 10, tum_pose: str = 'base',
           progress: Progress | None = None) -> ExportResult:
    """Convert ``source`` into ``target`` at ``out`` (must not exist)."""
    target = Target(target)
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ExportError(f'{out} exists already; not overwriting it (choose another --out)')
    if not out.parent.is_dir():
        raise ExportError(f'cannot write {out}: folder {out.parent} does not exist')
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise ExportError(f'cannot write {out}: folder {out.parent} is not writable')
    tick = progress or (lambda n: None)
    try:
        if target is Target.MCAP:
            return _to_mcap(source, out, bag_options, qos_reliability, qos_depth, tick)
        if target is Target.NATIVE:
            return _to_native(source, out, tick)
        if target is Target.EUROC:
            return _to_euroc(source, out, tick)
        if tum_pose not in tum.POSES:
            raise ExportError(f'TUM pose {tum_pose!r}: expected one of {", ".join(tum.POSES)}')
        return _to_tum(source, out, tum_pose, tick)
    except ExportError:
        raise
    except VslamWeatherError as err:
        raise ExportError(str(err)) from err


def _partial(out: Path) -> Path:
    return out.with_name(f'.{out.name}.partial-{os.getpid()}')


def _to_mcap(source: ExportSource, out: Path, options: bagfmt.BagOptions, reliability: str,
             depth: int, tick: Progress) -> ExportResult:
    rig, meta = source.rig, source.meta
    qos = bagfmt.player_qos(reliability, depth)
    topics = dict(bagfmt.DEFAULT_TOPIC_TYPES)
    custom = {META_KEY: yaml.safe_dump(
        meta.to_yaml_dict(frame_count=source.count, has_depth=False), sort_keys=False)}
    work = _partial(out)
    frames = 0
    writer = bagfmt.BagWriter(work, options=options, custom_data=custom)
    try:
        with writer:
            for topic, msgtype in topics.items():
                writer.add_topic(topic, msgtype, qos[topic])
            for frame in source.frames():
                stamp = frame.stamp_ns
                if frames == 0:
                    writer.write(TOPICS.tf_static, stamp, bagfmt.serialize(
                        bagfmt.static_tf_message(rig, stamp), bagfmt.TF_MESSAGE))
                _write_frame(writer, rig, frame)
                frames += 1
                tick(1)
        _rename_bag(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return ExportResult(Target.MCAP, out, frames, writer.message_count)


def _write_frame(writer: bagfmt.BagWriter, rig: StereoRig, frame: StereoFrame) -> None:
    """One frame as the player publishes it: clock, images, infos, odometry, /tf; one stamp."""
    stamp = frame.stamp_ns
    ser = bagfmt.serialize
    writer.write(TOPICS.clock, stamp, ser(bagfmt.clock_message(stamp), bagfmt.CLOCK))
    for cam, rgb in (('left', frame.left_rgb), ('right', frame.right_rgb)):
        writer.write(TOPICS.image(cam), stamp, ser(
            bagfmt.image_message(rgb, stamp, FRAME_IDS.optical(cam)), bagfmt.IMAGE))
    for cam in ('left', 'right'):
        writer.write(TOPICS.info(cam), stamp, ser(
            bagfmt.camera_info_message(rig, cam, stamp, FRAME_IDS.optical(cam)),
            bagfmt.CAMERA_INFO))
    T_map_base = ned_to_map(frame.T_ned_body)  # noqa: N806
    writer.write(TOPICS.odom, stamp, ser(bagfmt.odometry_message(T_map_base, stamp),
                                         bagfmt.ODOMETRY))
    writer.write(TOPICS.tf, stamp, ser(bagfmt.tf_message(T_map_base, stamp), bagfmt.TF_MESSAGE))


def _rename_bag(work: Path, out: Path) -> None:
    """The bag's file is named after its folder: rename both, and the metadata entries."""
    mcap_old = work / f'{work.name}.mcap'
    mcap_new = work / f'{out.name}.mcap'
    os.replace(mcap_old, mcap_new)
    meta_path = work / 'metadata.yaml'
    text = meta_path.read_text().replace(f'{work.name}.mcap', f'{out.name}.mcap')
    meta_path.write_text(text)
    os.replace(work, out)


def _to_native(source: ExportSource, out: Path, tick: Progress) -> ExportResult:
    frames = 0
    with SequenceWriter(out, meta=source.meta, png_level=1) as writer:
        for frame in source.frames():
            writer.write(frame.stamp_ns, frame.left_rgb, frame.right_rgb, frame.T_ned_body)
            frames += 1
            tick(1)
    dropped = source.stats.dropped_total if source.stats else 0
    return ExportResult(Target.NATIVE, out, frames, dropped=dropped)


def _to_euroc(source: ExportSource, out: Path, tick: Progress) -> ExportResult:
    work = _partial(out)
    try:
        writer = euroc.EurocWriter(work, source.rig, source.meta.rate_hz)
        try:
            if source.png_paths is not None:  # native: copy the PNGs, no decode/encode
                seq = open_sequence(source.path)
                for i, rec in enumerate(seq.records):
                    writer.add(rec.stamp_ns, ned_to_map(rec.T_ned_body),
                               png_paths=source.png_paths(i))
                    tick(1)
            else:
                for frame in source.frames():
                    writer.add(frame.stamp_ns, ned_to_map(frame.T_ned_body),
                               rgb=(frame.left_rgb, frame.right_rgb))
                    tick(1)
        finally:
            writer.close()
        os.replace(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return ExportResult(Target.EUROC, out, writer.count)


def _to_tum(source: ExportSource, out: Path, pose: str, tick: Progress) -> ExportResult:
    T_base_cam = base_to_optical(source.rig.mount_ned('left'))  # noqa: N806

    def poses() -> Iterator[tuple[int, Pose]]:
        if source.kind == 'native':  # no pixels needed
            items = ((r.stamp_ns, r.T_ned_body) for r in open_sequence(source.path).records)
        else:
            items = ((f.stamp_ns, f.T_ned_body) for f in source.frames())
        for stamp, body in items:
            T_map_base = ned_to_map(body)  # noqa: N806
            yield stamp, T_map_base if pose == 'base' else T_map_base.compose(T_base_cam)
            tick(1)

    count = tum.write_tum(out, poses())
    return ExportResult(Target.TUM, out, count)


def pose_identical(a: Pose, b: Pose) -> bool:
    return bool(np.array_equal(a.position, b.position) and np.array_equal(a.quat_wxyz,
                                                                          b.quat_wxyz))
