"""Where the player's frames come from: the :class:`FrameSource` protocol and its registry.

The player loop knows nothing about files.  A source declares its output *channels* (topic,
ROS type name, frame ids, optional recorded QoS), the recorded stamp of each frame (the
schedule, known before anything is decoded) and loads one frame at a time, from any thread.
A loaded :class:`SourceFrame` is a list of ``(channel index, payload)``; a payload is either

- ``bytes``: an already serialized CDR message (a bag source), published as is, or
- a plain value the node turns into a message: an HxWx3 uint8 RGB array (``Image``),
  a :class:`CameraInfoPayload` (``CameraInfo``), a :class:`~vslam_weather_ros.frames.Pose`
  ``T_map_base`` in REP-103 (``Odometry``).

So this module stays free of rclpy (it is core), a bag source needs no decode, and the native
source needs no ROS types.  New kinds register with :func:`register_source`; ``bag`` is looked
up lazily in ``vslam_weather_ros.playback.bag_source`` so the native path never imports it.
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib
import logging
from pathlib import Path
from typing import Any, Callable, Optional, Protocol, Sequence

import numpy as np

from vslam_weather_ros.camera import CAMERAS, StereoRig
from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.frames import body_ned_to_base_flu
from vslam_weather_ros.paths import is_bag, is_native_sequence
from vslam_weather_ros.playback.png_decode import decode_rgb8
from vslam_weather_ros.topics import FRAME_IDS, FrameIds, TOPICS, Topics

_LOG = logging.getLogger(__name__)

IMAGE_TYPE = 'sensor_msgs/msg/Image'
CAMERA_INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
ODOMETRY_TYPE = 'nav_msgs/msg/Odometry'


@dataclass(frozen=True)
class Channel:
    """One output topic of a source.

    Attributes:
        topic: default topic name (remappable with ``--ros-args -r``).
        type_name: ROS 2 type, ``pkg/msg/Type``.
        frame_id: header frame id for payloads the node converts.
        child_frame_id: Odometry's child frame.
        reliability: recorded offered reliability (``reliable``/``best_effort``) to honour, or
            None for the player's ``qos`` parameter.
        transient_local: latched topic (``/tf_static``-like): published once, kept for late
            joiners.
    """

    topic: str
    type_name: str
    frame_id: str = ''
    child_frame_id: str = ''
    reliability: Optional[str] = None
    transient_local: bool = False


@dataclass(frozen=True)
class CameraInfoPayload:
    """Intrinsics of one camera of the rig; the node builds its CameraInfo with the frame stamp."""

    rig: StereoRig
    camera: str


@dataclass(frozen=True)
class SourceFrame:
    """One frame's worth of output, published together with one stamp."""

    index: int
    stamp_ns: int
    items: tuple[tuple[int, Any], ...]


class FrameSource(Protocol):
    """What the player plays. Implementations must allow :meth:`load` from several threads."""

    #: Sequence id for logs and the end report.
    sequence_id: str
    #: Output topics, indexed by the channel numbers used in :attr:`SourceFrame.items`.
    channels: tuple[Channel, ...]
    #: The stereo rig for static TF, or None if the source does not know it.
    rig: Optional[StereoRig]

    @property
    def stamps_ns(self) -> Sequence[int]:
        """Recorded stamp of every frame, strictly increasing (the schedule)."""

    def load(self, index: int) -> SourceFrame:
        """Read (and decode) frame ``index``; raises SequenceError on bad data."""

    def describe(self) -> str:
        """One line for the log: kind, path, frame count."""

    def close(self) -> None:
        ...


class NativeFrameSource:
    """Frames of a native sequence folder: two decoded PNGs, intrinsics and the car pose."""

    def __init__(self, path: Path, *, topics: Topics = TOPICS, frame_ids: FrameIds = FRAME_IDS
                 ) -> None:
        from vslam_weather_ros.formats.native import open_sequence, read_png_rgb

        self._read_png_general = read_png_rgb
        #: our writer's PNG layout decodes ~1.8x faster (playback.png_decode); a sequence whose
        #: first image is not in it (AirSim's, OpenCV's) is not tried again
        self._fast_png = True
        self.sequence = open_sequence(path)
        self.sequence_id = self.sequence.sequence_id
        self.rig = self._checked_rig()
        self.channels = (
            Channel(topics.left_image, IMAGE_TYPE, frame_ids.left_optical),
            Channel(topics.right_image, IMAGE_TYPE, frame_ids.right_optical),
            Channel(topics.left_info, CAMERA_INFO_TYPE, frame_ids.left_optical),
            Channel(topics.right_info, CAMERA_INFO_TYPE, frame_ids.right_optical),
            Channel(topics.odom, ODOMETRY_TYPE, frame_ids.map, frame_ids.base),
        )
        self._infos = tuple(CameraInfoPayload(self.rig, cam) for cam in CAMERAS)
        self._stamps = [r.stamp_ns for r in self.sequence.records]

    def _checked_rig(self) -> StereoRig:
        """The rig of ``sequence.yaml``, or the paper's scaled to the images when absent.

        A folder without ``sequence.yaml`` (AirSim's own, or hand-made) states no intrinsics;
        the paper's 90 deg field of view at the images' resolution is the honest guess.  A rig
        that *is* declared must match the images, else CameraInfo would lie.
        """
        first = self.sequence.records[0]
        height, width = self._read_png(first.left_path).shape[:2]
        rig = self.sequence.rig
        if (width, height) == (rig.width, rig.height):
            return rig
        if self.sequence.meta is None:
            _LOG.info('%s: no sequence.yaml; assuming the paper rig at %dx%d',
                      self.sequence.path, width, height)
            return StereoRig.paper(width, height)
        raise SequenceError(f'{first.left_path}: image is {width}x{height} but sequence.yaml '
                            f'declares {rig.width}x{rig.height}')

    def _read_png(self, path: Path) -> np.ndarray:
        """Decode one image: the fast path while it applies, else OpenCV (which reports errors)."""
        if self._fast_png:
            try:
                data = path.read_bytes()
            except OSError:
                data = b''
            rgb = decode_rgb8(data) if data else None
            if rgb is not None:
                return rgb
            self._fast_png = False
        return self._read_png_general(path)

    @property
    def stamps_ns(self) -> Sequence[int]:
        return self._stamps

    def __len__(self) -> int:
        return len(self._stamps)

    def load(self, index: int) -> SourceFrame:
        rec = self.sequence.records[index]
        left, right = self._read_png(rec.left_path), self._read_png(rec.right_path)
        for img, path in ((left, rec.left_path), (right, rec.right_path)):
            if img.shape[:2] != (self.rig.height, self.rig.width):
                raise SequenceError(f'{path}: image is {img.shape[1]}x{img.shape[0]}, the '
                                    f'sequence is {self.rig.width}x{self.rig.height}')
        T_map_base = body_ned_to_base_flu(rec.T_ned_body)  # noqa: N806
        return SourceFrame(index, rec.stamp_ns, ((0, left), (1, right), (2, self._infos[0]),
                                                 (3, self._infos[1]), (4, T_map_base)))

    def describe(self) -> str:
        return (f'native {self.sequence.path} ({len(self)} frames, '
                f'{self.rig.width}x{self.rig.height})')

    def close(self) -> None:
        pass


SourceFactory = Callable[..., FrameSource]
_FACTORIES: dict[str, SourceFactory] = {'native': NativeFrameSource}
#: kinds whose implementation is imported on first use: kind -> 'module:attribute'
_LAZY: dict[str, str] = {'bag': 'vslam_weather_ros.playback.bag_source:BagFrameSource'}


def register_source(kind: str, factory: SourceFactory) -> None:
    """Add a source kind; ``factory(path, topics=..., frame_ids=...)`` returns a FrameSource."""
    _FACTORIES[kind] = factory


def detect_kind(path: Path) -> str:
    """``native`` or ``bag`` for a folder/file, else SequenceError saying what is there."""
    if is_native_sequence(path):
        return 'native'
    if is_bag(path):
        return 'bag'
    if not path.exists():
        raise SequenceError(f'{path}: no such sequence folder or bag')
    if path.is_dir():
        entries = sorted(p.name for p in path.iterdir())[:8]
        raise SequenceError(f'{path}: neither a native sequence (no airsim_rec.txt) nor a '
                            f'rosbag2 folder (no metadata.yaml); contains: '
                            f'{", ".join(entries) or "nothing"}')
    raise SequenceError(f'{path}: not a sequence folder or .mcap bag')


def open_source(path: Path, kind: str | None = None, **options: Any) -> FrameSource:
    """Open a sequence for playback with the source registered for its kind."""
    kind = kind or detect_kind(path)
    if kind not in _FACTORIES and kind in _LAZY:
        module, attr = _LAZY[kind].split(':')
        try:
            _FACTORIES[kind] = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise SequenceError(f'{path}: playing {kind} sequences is not available in this '
                                f'installation ({err})') from err
    if kind not in _FACTORIES:
        raise SequenceError(f'{path}: unknown sequence kind {kind!r}; known: '
                            f'{", ".join(sorted({*_FACTORIES, *_LAZY}))}')
    return _FACTORIES[kind](path, **options)
