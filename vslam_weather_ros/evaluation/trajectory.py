"""Timestamped 3-D trajectories and the readers/writers the evaluation accepts.

A :class:`Trajectory` is what every source turns into: int64 nanosecond stamps, positions in
metres and w-x-y-z quaternions of ``T_frame_child`` (by default ``map`` -> ``base_link``, REP-103
FLU).  Sources: TUM text files (what most SLAM systems write), header-driven CSV, rosbag2
folders / bare MCAP files (``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
``PoseWithCovarianceStamped``, read without rclpy through ``rosbags`` or ``mcap_ros2``; or one
transform of a ``tf2_msgs/TFMessage`` topic, for SLAM nodes that publish their pose only on
``/tf``) and the ground truth of a native sequence folder (car pose, NED -> FLU).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence, TYPE_CHECKING

import numpy as np

from vslam_weather_ros.errors import EvaluationError, SequenceError, VslamWeatherError
from vslam_weather_ros.formats import tum
from vslam_weather_ros.frames import matrix_to_quat, Pose, quat_normalize, quat_to_matrix
from vslam_weather_ros.stamps import seconds_text_to_ns, stamp_to_ns

if TYPE_CHECKING:
    from vslam_weather_ros.camera import StereoRig

#: Message types a bag topic may carry (rosbags spelling).
POSE_MSGTYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped',
                 'geometry_msgs/msg/PoseWithCovarianceStamped')
TF_MSGTYPE = 'tf2_msgs/msg/TFMessage'
#: The TF topic ``read_bag(..., tf_frames=...)`` reads when no topic is given.
TF_TOPIC = '/tf'


@dataclass(frozen=True)
class Trajectory:
    """Poses ``T_frame_child`` at strictly increasing stamps.

    Attributes:
        stamps_ns: (N,) int64 nanoseconds.
        positions_m: (N, 3) float64 child origin in ``frame_id``.
        quats_wxyz: (N, 4) float64 unit quaternions, w >= 0.
        frame_id: parent frame name (informative only).
        child_frame_id: child frame name (informative only).
        source: where it was read from, for messages and reports.
    """

    stamps_ns: np.ndarray
    positions_m: np.ndarray
    quats_wxyz: np.ndarray
    frame_id: str = 'map'
    child_frame_id: str = 'base_link'
    source: str = ''

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        pos = np.asarray(self.positions_m, dtype=float).reshape(-1, 3)
        quat = np.asarray(self.quats_wxyz, dtype=float).reshape(-1, 4)
        where = self.source or 'trajectory'
        if not len(stamps) == len(pos) == len(quat):
            raise EvaluationError(
                f'{where}: {len(stamps)} stamps, {len(pos)} positions, {len(quat)} orientations')
        if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
            raise EvaluationError(f'{where}: pose values contain NaN or infinity')
        norms = np.linalg.norm(quat, axis=1)
        if len(quat) and (norms < 1e-6).any():
            raise EvaluationError(f'{where}: zero-length quaternion at pose '
                                  f'{int(np.argmax(norms < 1e-6))}')
        if len(stamps) > 1 and (np.diff(stamps) <= 0).any():
            bad = int(np.argmax(np.diff(stamps) <= 0)) + 1
            raise EvaluationError(
                f'{where}: stamps must strictly increase (pose {bad}: {stamps[bad]} ns after '
                f'{stamps[bad - 1]} ns)')
        object.__setattr__(self, 'stamps_ns', stamps)
        object.__setattr__(self, 'positions_m', pos)
        object.__setattr__(self, 'quats_wxyz', quat_normalize(quat) if len(quat) else quat)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @classmethod
    def from_unsorted(cls, stamps_ns: Sequence[int], positions_m: np.ndarray,
                      quats_wxyz: np.ndarray, **kwargs: str) -> Trajectory:
        """Sort by stamp and drop exact duplicate stamps (bags may repeat a message)."""
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        order = np.argsort(stamps, kind='stable')
        stamps = stamps[order]
        keep = np.ones(len(stamps), dtype=bool)
        keep[1:] = np.diff(stamps) > 0
        pos = np.asarray(positions_m, dtype=float).reshape(-1, 3)[order][keep]
        quat = np.asarray(quats_wxyz, dtype=float).reshape(-1, 4)[order][keep]
        return cls(stamps[keep], pos, quat, **kwargs)

    @classmethod
    def from_matrices(cls, stamps_ns: Sequence[int], T: np.ndarray,  # noqa: N803
                      **kwargs: str) -> Trajectory:
        mats = np.asarray(T, dtype=float).reshape(-1, 4, 4)
        quats = matrix_to_quat(mats[:, :3, :3]) if len(mats) else np.zeros((0, 4))
        return cls(np.asarray(stamps_ns, dtype=np.int64), mats[:, :3, 3], quats, **kwargs)

    def matrices(self) -> np.ndarray:
        """(N, 4, 4) homogeneous transforms."""
        out = np.tile(np.eye(4), (len(self), 1, 1))
        if len(self):
            out[:, :3, :3] = quat_to_matrix(self.quats_wxyz)
            out[:, :3, 3] = self.positions_m
        return out

    def subset(self, indices: np.ndarray | Sequence[int]) -> Trajectory:
        idx = np.asarray(indices, dtype=np.int64)
        return Trajectory(self.stamps_ns[idx], self.positions_m[idx], self.quats_wxyz[idx],
                          self.frame_id, self.child_frame_id, self.source)

    def cumulative_distance_m(self) -> np.ndarray:
        """(N,) path length from the first pose (0 at index 0)."""
        if len(self) == 0:
            return np.zeros(0)
        steps = np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    @property
    def path_length_m(self) -> float:
        dist = self.cumulative_distance_m()
        return float(dist[-1]) if len(dist) else 0.0

    @property
    def duration_s(self) -> float:
        return float(self.stamps_ns[-1] - self.stamps_ns[0]) * 1e-9 if len(self) > 1 else 0.0


# --------------------------------------------------------------------------------------------
# TUM

def read_tum(path: Path | str) -> Trajectory:
    """TUM RGB-D format: ``timestamp tx ty tz qx qy qz qw`` per line (seconds; ``#`` comments)."""
    path = Path(path)
    try:
        poses = list(tum.read_tum(path))
    except (OSError, UnicodeDecodeError) as err:
        raise EvaluationError(f'{path}: cannot read TUM trajectory: {err}') from err
    except SequenceError as err:
        raise EvaluationError(str(err)) from err
    if not poses:
        raise EvaluationError(f'{path}: no poses in TUM trajectory')
    return Trajectory(np.array([stamp for stamp, _ in poses], dtype=np.int64),
                      np.array([pose.position for _, pose in poses]),
                      np.array([pose.quat_wxyz for _, pose in poses]), source=str(path))


def write_tum(path: Path | str, traj: Trajectory) -> Path:
    """Write TUM text via a temporary name, so a crash never leaves half a file."""
    path = Path(path)
    tum.write_tum(path, ((int(stamp), Pose(p, q)) for stamp, p, q in
                         zip(traj.stamps_ns, traj.positions_m, traj.quats_wxyz)))
    return path


class TumWriter:
    """Append poses one by one (the VO node writes as it goes); flushes every line."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise EvaluationError(f'{self.path} exists; refusing to overwrite a trajectory')
        self._tmp = self.path.with_name(f'.{self.path.name}.partial')
        try:
            self._file = self._tmp.open('w')
        except OSError as err:
            raise EvaluationError(f'{self.path}: cannot write the trajectory: '
                                  f'{err.strerror or err}') from err
        self._file.write(tum.HEADER + '\n')

    def write(self, stamp_ns: int, position_m: Iterable[float],
              quat_wxyz: Iterable[float]) -> None:
        self._file.write(tum.format_line(stamp_ns, position_m, quat_wxyz) + '\n')
        self._file.flush()

    def abort(self) -> None:
        """Drop the partial file (an offline run that failed leaves no trajectory)."""
        if not self._file.closed:
            self._file.close()
        self._tmp.unlink(missing_ok=True)

    def close(self) -> Path:
        if not self._file.closed:
            self._file.close()
            self._tmp.replace(self.path)
        return self.path

    def __enter__(self) -> TumWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# CSV

_STAMP_NS_NAMES = ('timestamp_ns', 'stamp_ns', 'time_ns', 'timestamp[ns]', 't_ns', 'nsec')
_STAMP_S_NAMES = ('timestamp', 'stamp', 'time', 't', 'timestamp_s', 'stamp_s', 'time_s',
                  'timestamp[s]')
_AXES = {
    'x': ('x', 'tx', 'pos_x', 'p_x', 'position_x', 'p_rs_r_x[m]', 'x[m]'),
    'y': ('y', 'ty', 'pos_y', 'p_y', 'position_y', 'p_rs_r_y[m]', 'y[m]'),
    'z': ('z', 'tz', 'pos_z', 'p_z', 'position_z', 'p_rs_r_z[m]', 'z[m]'),
    'qw': ('qw', 'q_w', 'orientation_w', 'rot_w', 'q_rs_w[]'),
    'qx': ('qx', 'q_x', 'orientation_x', 'rot_x', 'q_rs_x[]'),
    'qy': ('qy', 'q_y', 'orientation_y', 'rot_y', 'q_rs_y[]'),
    'qz': ('qz', 'q_z', 'orientation_z', 'rot_z', 'q_rs_z[]'),
}


def _norm_header(name: str) -> str:
    return name.strip().lstrip('#').strip().lower().replace(' ', '').replace('.', '_')


def read_csv(path: Path | str) -> Trajectory:
    """Header-driven CSV (comma, tab or semicolon): a stamp column, x y z and qw qx qy qz.

    Stamp columns named ``*_ns`` / ``[ns]`` are integer nanoseconds, others (``timestamp``,
    ``time``...) seconds; a seconds column whose values all exceed 1e12 is taken as ns (EuRoC
    writes ``#timestamp`` in ns), the same rule as the native reader's ms/ns guess.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise EvaluationError(f'{path}: cannot read CSV trajectory: {err}') from err
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if len(lines) < 2:
        raise EvaluationError(f'{path}: CSV needs a header line and at least one pose')
    dialect = '\t' if '\t' in lines[0] else (';' if ';' in lines[0] else ',')
    reader = csv.reader(lines, delimiter=dialect)
    header = [_norm_header(h) for h in next(reader)]
    index = {name: i for i, name in enumerate(header)}

    def column(names: Sequence[str]) -> int | None:
        return next((index[n] for n in names if n in index), None)

    stamp_col = column(_STAMP_NS_NAMES)
    stamp_is_ns = stamp_col is not None
    if stamp_col is None:
        stamp_col = column(_STAMP_S_NAMES)
    cols = {axis: column(names) for axis, names in _AXES.items()}
    missing = [axis for axis, col in cols.items() if col is None]
    if stamp_col is None or missing:
        what = (['timestamp'] if stamp_col is None else []) + missing
        raise EvaluationError(
            f'{path}: CSV header lacks column(s) {", ".join(what)} '
            f'(need timestamp[_ns], x, y, z, qw, qx, qy, qz; got {", ".join(header)})')
    stamps_text: list[str] = []
    rows: list[list[float]] = []
    for lineno, row in enumerate(reader, start=2):
        try:
            stamps_text.append(row[stamp_col])
            rows.append([float(row[cols[a]]) for a in ('x', 'y', 'z', 'qw', 'qx', 'qy', 'qz')])
        except (IndexError, ValueError) as err:
            raise EvaluationError(f'{path}:{lineno}: malformed row: {err}') from err
    try:
        if stamp_is_ns or all(float(s) > 1e12 for s in stamps_text):
            stamps = [int(s.strip().split('.')[0]) for s in stamps_text]
        else:
            stamps = [seconds_text_to_ns(s) for s in stamps_text]
    except ValueError as err:
        raise EvaluationError(f'{path}: bad timestamp: {err}') from err
    data = np.asarray(rows)
    return Trajectory(np.asarray(stamps, dtype=np.int64), data[:, :3], data[:, 3:],
                      source=str(path))


def write_csv(path: Path | str, traj: Trajectory) -> Path:
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.partial')
    with tmp.open('w', newline='') as out:
        writer = csv.writer(out)
        writer.writerow(['timestamp_ns', 'x', 'y', 'z', 'qw', 'qx', 'qy', 'qz'])
        for stamp, p, q in zip(traj.stamps_ns, traj.positions_m, traj.quats_wxyz):
            writer.writerow([int(stamp), *(f'{v:.9f}' for v in p), *(f'{v:.9f}' for v in q)])
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------------------------
# bags

def _pose_of(msg: object) -> tuple[int, list[float], list[float], str, str]:
    """(stamp_ns, xyz, wxyz, frame, child) of an Odometry / PoseStamped-like message."""
    header = msg.header  # type: ignore[attr-defined]
    stamp_ns = stamp_to_ns(header.stamp)
    pose = msg.pose  # type: ignore[attr-defined]
    child = getattr(msg, 'child_frame_id', '') or ''
    if hasattr(pose, 'pose'):  # Odometry / PoseWithCovarianceStamped carry PoseWithCovariance
        pose = pose.pose
    p, q = pose.position, pose.orientation
    return stamp_ns, [p.x, p.y, p.z], [q.w, q.x, q.y, q.z], header.frame_id, child


def parse_tf_frames(text: str) -> tuple[str, str]:
    """``'map:camera_link'`` -> ``('map', 'camera_link')`` (``--tf``); EvaluationError if not."""
    parent, sep, child = text.partition(':')
    if not sep or not parent.strip('/') or not child.strip('/') or ':' in child:
        raise EvaluationError(f'--tf {text!r}: expected PARENT:CHILD, e.g. map:camera_link')
    return parent.strip('/'), child.strip('/')


def _tf_poses(messages: Iterable[object], frames: tuple[str, str], where: str
              ) -> Iterable[tuple[int, list[float], list[float], str, str]]:
    """Poses of the one transform ``frames`` (parent, child) in decoded TFMessages.

    Frame names compare without a leading ``/`` (ROS 1 bags).  Only the direct transform is
    read: a chain (``map`` -> ``odom`` -> ``base_link``) would need tf2's interpolation.
    """
    seen: set[tuple[str, str]] = set()
    found = False
    for msg in messages:
        for t in msg.transforms:  # type: ignore[attr-defined]
            pair = (t.header.frame_id.lstrip('/'), t.child_frame_id.lstrip('/'))
            seen.add(pair)
            if pair != frames:
                continue
            found = True
            tr, q = t.transform.translation, t.transform.rotation
            yield (stamp_to_ns(t.header.stamp), [tr.x, tr.y, tr.z], [q.w, q.x, q.y, q.z],
                   pair[0], pair[1])
    if not found:
        have = ', '.join(f'{a}:{b}' for a, b in sorted(seen)) or 'none'
        raise EvaluationError(f'{where}: no transform {frames[0]}:{frames[1]}; '
                              f'transforms there: {have}')


def _collect(items: Iterable[tuple[int, list[float], list[float], str, str]],
             source: str) -> Trajectory:
    stamps, pos, quat = [], [], []
    frame, child = 'map', 'base_link'
    for stamp_ns, xyz, wxyz, frame_id, child_id in items:
        stamps.append(stamp_ns)
        pos.append(xyz)
        quat.append(wxyz)
        frame, child = frame_id or frame, child_id or child
    if not stamps:
        raise EvaluationError(f'{source}: no messages')
    return Trajectory.from_unsorted(stamps, np.asarray(pos), np.asarray(quat), frame_id=frame,
                                    child_frame_id=child, source=source)


def read_bag(path: Path | str, topic: str | None = None,
             tf_frames: tuple[str, str] | None = None) -> Trajectory:
    """Poses of one topic of a rosbag2 folder (sqlite3 or MCAP) or of a bare ``.mcap`` file.

    Header stamps, not receive times, are used: the estimate must be compared at the time of the
    image it was computed from.  With no ``topic`` the single pose topic of the bag is taken.
    ``tf_frames`` (parent, child) reads that transform from the TFMessage topic ``topic``
    (default ``/tf``) instead.
    """
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap' and not (path.parent / 'metadata.yaml').exists():
        return _read_bare_mcap(path, topic, tf_frames)
    bag_dir = path.parent if path.is_file() else path
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import get_typestore, Stores

    try:
        with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            if tf_frames is not None:
                tf_topic = _pick_tf_topic([(c.topic, c.msgtype) for c in reader.connections],
                                          topic, bag_dir)
                chosen = [c for c in reader.connections if c.topic == tf_topic]
                where = f'{bag_dir}:{tf_topic}'
                msgs = (reader.deserialize(raw, conn.msgtype)
                        for conn, _, raw in reader.messages(connections=chosen))
                return _collect(_tf_poses(msgs, tf_frames, where), where)
            pose_conns = [c for c in reader.connections if c.msgtype in POSE_MSGTYPES]
            conns = _pick_topic([(c.topic, c.msgtype) for c in pose_conns],
                                [(c.topic, c.msgtype) for c in reader.connections], topic,
                                bag_dir)
            chosen = [c for c in pose_conns if c.topic == conns]
            items = (_pose_of(reader.deserialize(raw, conn.msgtype))
                     for conn, _, raw in reader.messages(connections=chosen))
            return _collect(items, f'{bag_dir}:{conns}')
    except (AnyReaderError, OSError, KeyError, ValueError) as err:
        raise EvaluationError(f'{bag_dir}: cannot read bag: {err}') from err


def _pick_topic(pose_topics: list[tuple[str, str]], all_topics: list[tuple[str, str]],
                topic: str | None, where: Path) -> str:
    names = sorted({t for t, _ in pose_topics})
    if topic is not None:
        if topic in names:
            return topic
        have = ', '.join(f'{t} ({m})' for t, m in sorted(set(all_topics))) or 'none'
        raise EvaluationError(
            f'{where}: no Odometry/PoseStamped topic {topic!r}; topics: {have}')
    if len(names) == 1:
        return names[0]
    if not names:
        raise EvaluationError(f'{where}: bag has no Odometry or PoseStamped topic')
    raise EvaluationError(
        f'{where}: several pose topics ({", ".join(names)}); choose one with --topic')


def _pick_tf_topic(all_topics: list[tuple[str, str]], topic: str | None, where: Path) -> str:
    wanted = topic or TF_TOPIC
    if (wanted, TF_MSGTYPE) in all_topics:
        return wanted
    have = ', '.join(f'{t} ({m})' for t, m in sorted(set(all_topics))) or 'none'
    raise EvaluationError(f'{where}: no TFMessage topic {wanted!r}; topics: {have}')


def _read_bare_mcap(path: Path, topic: str | None,
                    tf_frames: tuple[str, str] | None = None) -> Trajectory:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    names = {'nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped',
             'geometry_msgs/msg/PoseWithCovarianceStamped'}
    try:
        with path.open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            channels = summary.channels.values() if summary else []
            schemas = summary.schemas if summary else {}
            topics = [(ch.topic, schemas[ch.schema_id].name if ch.schema_id in schemas else '?')
                      for ch in channels]
            if tf_frames is not None:
                tf_topic = _pick_tf_topic(topics, topic, path)
                where = f'{path}:{tf_topic}'
                msgs = (msg for _, _, _, msg in reader.iter_decoded_messages(topics=[tf_topic]))
                return _collect(_tf_poses(msgs, tf_frames, where), where)
            pose_topics = [(t, m) for t, m in topics if m in names]
            chosen = _pick_topic(pose_topics, topics, topic, path)
            items = (_pose_of(msg) for _, _, _, msg in
                     reader.iter_decoded_messages(topics=[chosen]))
            return _collect(items, f'{path}:{chosen}')
    except VslamWeatherError:
        raise
    except Exception as err:  # noqa: BLE001 - mcap raises many unrelated types on bad files
        raise EvaluationError(f'{path}: cannot read MCAP file: {err}') from err


# --------------------------------------------------------------------------------------------
# native ground truth and the dispatcher

def read_native_ground_truth(path: Path | str) -> Trajectory:
    """Car pose of a native sequence folder as ``map`` -> ``base_link`` (FLU)."""
    from vslam_weather_ros.formats.native import open_sequence
    from vslam_weather_ros.frames import body_ned_to_base_flu

    seq = open_sequence(Path(path))
    stamps, pos, quat = [], [], []
    for rec in seq.records:
        pose = body_ned_to_base_flu(rec.T_ned_body)
        stamps.append(rec.stamp_ns)
        pos.append(pose.position)
        quat.append(pose.quat_wxyz)
    if not stamps:
        raise EvaluationError(f'{path}: sequence has no frames')
    return Trajectory(np.asarray(stamps, dtype=np.int64), np.asarray(pos), np.asarray(quat),
                      source=str(path))


#: Estimate frames ``evaluate --est-frame`` accepts: the car, or the left camera's optical frame.
EST_FRAMES = ('base_link', 'left_optical')


def optical_to_base_matrices(T_w_c: np.ndarray, rig: StereoRig) -> np.ndarray:  # noqa: N803
    """(..., 4, 4) left-camera poses (optical axes) -> car poses: ``T_bc T_w_c T_bc^-1``.

    ``T_bc`` is ``base_link`` -> the rig's left optical frame; the result is the car in a map
    whose origin is the car when the camera was at the camera world's origin.
    """
    from vslam_weather_ros.frames import base_to_optical

    T_bc = base_to_optical(rig.mount_ned('left')).matrix()  # noqa: N806
    return T_bc @ np.asarray(T_w_c, dtype=float) @ np.linalg.inv(T_bc)


def optical_to_base(camera: Trajectory, rig: StereoRig) -> Trajectory:
    """Left-camera trajectory (ORB-SLAM3's ``CameraTrajectory.txt``) -> ``map``->``base_link``.

    ORB-SLAM3 writes ``T_w_c`` with the world = the first camera frame, so the car starts at the
    identity and start-anchored metrics (the paper's) compare it directly with the ground truth.
    """
    mats = optical_to_base_matrices(camera.matrices(), rig)
    return Trajectory.from_matrices(camera.stamps_ns, mats, frame_id='map',
                                    child_frame_id='base_link', source=camera.source)


def is_native_sequence(path: Path) -> bool:
    return path.is_dir() and (path / 'airsim_rec.txt').is_file()


def is_bag(path: Path) -> bool:
    return (path.is_dir() and (path / 'metadata.yaml').is_file()) or path.suffix in (
        '.mcap', '.db3')


def load_trajectory(path: Path | str, *, topic: str | None = None,
                    tf_frames: tuple[str, str] | None = None) -> Trajectory:
    """Read any supported source, chosen by what the path is (folder kind, then suffix).

    ``topic`` and ``tf_frames`` apply to bags (see :func:`read_bag`).
    """
    path = Path(path)
    if not path.exists():
        raise EvaluationError(f'{path}: no such file or folder')
    if is_native_sequence(path):
        return read_native_ground_truth(path)
    if is_bag(path):
        return read_bag(path, topic, tf_frames)
    if path.is_dir():
        raise EvaluationError(
            f'{path}: folder is neither a native sequence (airsim_rec.txt) nor a rosbag2 bag '
            f'(metadata.yaml)')
    if topic is not None or tf_frames is not None:
        raise EvaluationError(f'{path}: --topic and --tf only apply to bags')
    if path.suffix.lower() in ('.csv', '.tsv'):
        return read_csv(path)
    return read_tum(path)
