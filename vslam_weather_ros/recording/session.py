"""The recorder's core: serialized messages in, rosbag2 MCAP and/or a native folder out.

The node only subscribes (raw) and calls :meth:`Recorder.on_message` with the bytes DDS
delivered; everything else happens here, without rclpy, so it is tested and benchmarked the
same way it runs.  MCAP stores the bytes untouched, on the caller's thread (one append).  The
native folder is fed through a queue to its own thread, so slow PNG encoding never blocks the
executor: a blocked executor lets DDS keep-last queues overflow, and the small topics
(odometry, camera info) overflow first (measured: 20 of 90 poses lost).  The native folder
needs pixels and poses:
images and odometry are decoded zero-copy with rosbags' CDR reader, assembled into stereo
frames by stamp, odometry (REP-103 ``map`` -> ``base_link``) turned back into the AirSim NED car
pose, and handed to the native writer (PNG encoding on its worker pool; each ``airsim_rec.txt``
line only after both images are on disk).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import queue
import threading
from typing import Any, Sequence

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import RecorderError, VslamWeatherError
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.formats.native import SequenceMeta, SequenceWriter
from vslam_weather_ros.frames import base_flu_to_body_ned
from vslam_weather_ros.recording.assembler import StereoAssembler, StereoFrame
from vslam_weather_ros.recording.stats import RecordingStats
from vslam_weather_ros.stamps import stamp_to_ns
from vslam_weather_ros.topics import TOPICS, Topics

FORMATS = ('mcap', 'native', 'both')


@dataclass(frozen=True)
class RecorderConfig:
    """Where and how to record.

    Attributes:
        out: output name. ``mcap``: a rosbag2 directory at ``out``; ``native``: a sequence
            folder at ``out``; ``both``: the folder at ``out`` and the bag at ``out_bag`` (the
            names ``--seq`` finds under a data root).
        fmt: ``mcap``, ``native`` or ``both``.
        bag: chunking/compression of the bag.
        png_level, workers: native PNG zlib level and encoder workers.
        topics: which names carry the stereo images, infos and odometry (for native).
        sequence_id: written into ``sequence.yaml`` and the bag's custom data.
        split_bytes, split_duration_s: start a new ``.mcap`` file of the bag past this size /
            log-time span (0 = never; see :class:`~vslam_weather_ros.formats.bag.SplitBagWriter`).
        native_backlog_bytes: messages queued for the native thread at most, and image bytes
            waiting for their pair or pose at most; beyond, the oldest are dropped (counted,
            e.g. ``native: backlog full``) instead of exhausting memory.
    """

    out: Path
    fmt: str = 'mcap'
    bag: bagfmt.BagOptions = field(default_factory=bagfmt.BagOptions)
    png_level: int = 1
    workers: int = 2
    topics: Topics = TOPICS
    sequence_id: str = ''
    split_bytes: int = 0
    split_duration_s: float = 0.0
    native_backlog_bytes: int = 1 << 30

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise RecorderError(f'recorder format {self.fmt!r}: expected mcap, native or both')
        if not str(self.out):
            raise RecorderError('recorder needs an output name (--out NAME)')

    @property
    def bag_path(self) -> Path | None:
        if self.fmt == 'mcap':
            return Path(self.out)
        if self.fmt == 'both':
            return Path(self.out).with_name(Path(self.out).name + '_bag')
        return None

    @property
    def native_path(self) -> Path | None:
        return Path(self.out) if self.fmt in ('native', 'both') else None


class Recorder:
    """Open outputs, take messages, close with a summary; refuses existing outputs.

    Call :meth:`add_topic` once per topic (with the QoS the publishers offer) before its
    messages; :meth:`on_message` is cheap for MCAP (one append) and decodes only the topics the
    native folder needs.
    """

    def __init__(self, config: RecorderConfig) -> None:
        self.config = config
        self.stats = RecordingStats()
        self._assembler = StereoAssembler(self.stats,
                                          max_pending_bytes=config.native_backlog_bytes)
        self._bag: bagfmt.BagWriter | bagfmt.SplitBagWriter | None = None
        self._native: SequenceWriter | None = None
        self._infos: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        t = config.topics
        self._image_topics = {t.left_image: 'left', t.right_image: 'right'}
        self._info_topics = {t.left_info: 'left', t.right_info: 'right'}
        self._closed = False
        self._queue: queue.Queue[tuple[str, bytes] | None] = queue.Queue()
        self._backlog = 0
        self._backlog_lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._worker_error: BaseException | None = None
        for path in (config.bag_path, config.native_path):
            if path is not None and (path.exists() or path.is_symlink()):
                raise RecorderError(f'output {path} exists already; not overwriting it '
                                    f'(choose another --out)')
        for path in (config.bag_path, config.native_path):
            if path is not None:
                _check_writable_parent(path)
        if config.bag_path is not None:
            custom = {'vslam_weather_ros.sequence_id': config.sequence_id} \
                if config.sequence_id else None
            if config.split_bytes or config.split_duration_s:
                self._bag = bagfmt.SplitBagWriter(
                    config.bag_path, options=config.bag, custom_data=custom,
                    max_bytes=config.split_bytes, max_duration_s=config.split_duration_s).open()
            else:
                self._bag = bagfmt.BagWriter(config.bag_path, options=config.bag,
                                             custom_data=custom).open()
        if config.native_path is not None:
            self._worker = threading.Thread(target=self._native_loop, name='native-recorder',
                                            daemon=True)
            self._worker.start()

    # ------------------------------------------------------------------ topics and messages
    def add_topic(self, topic: str, msgtype: str,
                  qos: Sequence[bagfmt.QosSpec] | bagfmt.QosSpec = ()) -> None:
        bagfmt.check_type(msgtype, topic)
        self._types[topic] = msgtype
        if self._bag is not None and not self._bag.has_topic(topic):
            self._bag.add_topic(topic, msgtype, qos)

    def on_message(self, topic: str, data: bytes | memoryview, recv_ns: int) -> None:
        """One message as delivered; ``recv_ns`` is the bag's log time (receive time)."""
        if self._closed:
            return
        self.stats.arrived[topic] += 1
        if self._bag is not None:
            self._bag.write(topic, recv_ns, data)
            self.stats.written[topic] += 1
        if self._worker is not None and self._wants_native(topic):
            self._enqueue(topic, bytes(data))

    def _wants_native(self, topic: str) -> bool:
        return (topic in self._image_topics or topic == self.config.topics.odom or
                (topic in self._info_topics and self._info_topics[topic] not in self._infos))

    def _enqueue(self, topic: str, data: bytes) -> None:
        if self._worker_error is not None:
            self.stats.drop('native: writer failed')
            return
        with self._backlog_lock:
            if self._backlog + len(data) > self.config.native_backlog_bytes:
                full = True
            else:
                full = False
                self._backlog += len(data)
        if full:
            self.stats.drop('native: backlog full')
            return
        self._queue.put((topic, data))

    def _native_loop(self) -> None:
        """Native thread: decode, assemble, write; errors end it and are re-raised on close."""
        while True:
            item = self._queue.get()
            if item is None:
                return
            topic, data = item
            try:
                self._to_native(topic, data)
            except VslamWeatherError as err:
                self.stats.drop(f'native: {err}')
            except BaseException as err:  # noqa: BLE001 - surfaced by close()
                self._worker_error = err
            finally:
                with self._backlog_lock:
                    self._backlog -= len(data)
            if self._worker_error is not None:
                return

    def _stop_worker(self) -> None:
        if self._worker is not None:
            self._queue.put(None)
            self._worker.join()
            self._worker = None

    def flush_if_due(self) -> None:
        """Call now and then (a timer) so slow topics reach the disk without new messages."""
        if self._bag is not None:
            self._bag.flush_if_due()

    def _to_native(self, topic: str, data: bytes | memoryview) -> None:
        camera = self._image_topics.get(topic)
        if camera is not None:
            msg = bagfmt.deserialize(data, bagfmt.IMAGE)
            stamp = stamp_to_ns(msg.header.stamp)
            self._write_frames(self._assembler.add_image(camera, stamp, bagfmt.image_rgb(msg)))
        elif topic == self.config.topics.odom:
            msg = bagfmt.deserialize(data, bagfmt.ODOMETRY)
            stamp = stamp_to_ns(msg.header.stamp)
            body = base_flu_to_body_ned(bagfmt.odometry_pose(msg))
            self._write_frames(self._assembler.add_pose(stamp, body))
        elif topic in self._info_topics and self._info_topics[topic] not in self._infos:
            self._infos[self._info_topics[topic]] = bagfmt.deserialize(data, bagfmt.CAMERA_INFO)

    def _write_frames(self, frames: list[StereoFrame]) -> None:
        for frame in frames:
            writer = self._native or self._open_native(frame)
            writer.write(frame.stamp_ns, frame.left_rgb, frame.right_rgb, frame.T_ned_body)
            self.stats.frames_written += 1

    def _rig(self, frame: StereoFrame) -> StereoRig:
        height, width = frame.left_rgb.shape[:2]
        if 'left' in self._infos and 'right' in self._infos:
            rig = bagfmt.rig_from_camera_info(self._infos['left'], self._infos['right'])
            if (rig.width, rig.height) == (width, height):
                return rig
        return StereoRig.paper(width, height)

    def _open_native(self, frame: StereoFrame) -> SequenceWriter:
        assert self.config.native_path is not None
        meta = SequenceMeta(sequence_id=self.config.sequence_id or self.config.native_path.name,
                            rig=self._rig(frame), epoch_ns=frame.stamp_ns,
                            extra={'recorded_by': 'vslam_weather_ros recorder'})
        try:
            self._native = SequenceWriter(self.config.native_path, meta=meta,
                                          png_level=self.config.png_level,
                                          workers=self.config.workers, atomic=False)
        except VslamWeatherError as err:
            raise RecorderError(str(err)) from err
        return self._native

    # ---------------------------------------------------------------------------- closing
    def close(self) -> RecordingStats:
        """Finish both outputs (summary + metadata.yaml; every queued PNG); idempotent."""
        if self._closed:
            return self.stats
        self._closed = True
        self._stop_worker()
        self._assembler.finish()
        errors: list[BaseException] = [self._worker_error] if self._worker_error else []
        for close in (self._close_bag, self._close_native):
            try:
                close()
            except BaseException as err:  # noqa: BLE001 - close the other output anyway
                errors.append(err)
        if errors:
            raise errors[0]
        return self.stats

    def _close_bag(self) -> None:
        if self._bag is not None:
            self._bag.set_custom_data('vslam_weather_ros.recording',
                                      json.dumps(self.stats.as_dict(), sort_keys=True))
            self._bag.close()

    def _close_native(self) -> None:
        if self._native is not None:
            self._native.close()

    def abort(self) -> None:
        """Stop after an error: keep what is complete on disk."""
        self._closed = True
        self._stop_worker()
        if self._bag is not None:
            self._bag.abort()
        if self._native is not None:
            self._native.abort()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @property
    def outputs(self) -> list[Path]:
        return [p for p in (self.config.bag_path, self.config.native_path) if p is not None]


def _check_writable_parent(path: Path) -> None:
    parent = path.parent
    if not parent.is_dir():
        raise RecorderError(f'cannot record to {path}: folder {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RecorderError(f'cannot record to {path}: folder {parent} is not writable')
