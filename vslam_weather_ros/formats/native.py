"""The dataset's native folder format: ``airsim_rec.txt`` + ``camera_info.csv`` + ``images/``.

Layout (exactly what the published dataset ships, plus an optional ``sequence.yaml``)::

    <sequence>/
      airsim_rec.txt     VehicleName TimeStamp POS_X POS_Y POS_Z Q_W Q_X Q_Y Q_Z ImageFile
                         (tab separated; car pose in AirSim NED; ImageFile = "left.png;right.png")
      camera_info.csv    TimeStamp,POS_X,POS_Y,POS_Z,Q_W,Q_X,Q_Y,Q_Z  (left camera pose, NED)
      images/fron_left_<stamp>.png, images/fron_right_<stamp>.png     (sic: "fron")
      depth/fron_left_<stamp>.png ...   optional, uint16 millimetres (see DEPTH_* below)
      sequence.yaml      provenance: world, weather, seed, intrinsics, rate, software version

Readers must take files written by AirSim and by people, so they are header-driven and tolerant:
tab or comma separated, any column order and case, extra columns ignored, CRLF, blank lines.
Timestamps may be milliseconds (AirSim's recorder) or nanoseconds (this package): the unit is
``sequence.yaml``'s ``stamp_unit`` when given, else decided from the median step between
consecutive stamps (<= 1000 -> ms, < 1e6 -> us, else ns) or, for a single frame, from the
magnitude (< 1e14 -> ms).  Everything is converted to int nanoseconds on read.

Writers write to a hidden temporary folder next to the target and rename it at the end, so a
killed generator never leaves a half sequence under the final name; with ``atomic=False`` (the
live recorder) they write in place and append each ``airsim_rec.txt`` line only after both its
images are on disk, so the folder is consistent up to its last line at any moment.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
import shutil
import threading
from typing import Any, Iterator, Sequence

import cv2
import numpy as np
from vslam_weather_ros import __version__
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.formats import png
from vslam_weather_ros.frames import body_to_camera, camera_to_body, Pose, quat_normalize
from vslam_weather_ros.weather import WeatherParams
import yaml

REC_FILE = 'airsim_rec.txt'
CAMERA_FILE = 'camera_info.csv'
META_FILE = 'sequence.yaml'
IMAGE_DIR = 'images'
DEPTH_DIR = 'depth'
CAMERA_PREFIX = {'left': 'fron_left', 'right': 'fron_right'}
REC_COLUMNS = ('VehicleName', 'TimeStamp', 'POS_X', 'POS_Y', 'POS_Z', 'Q_W', 'Q_X', 'Q_Y', 'Q_Z',
               'ImageFile')
CAMERA_COLUMNS = ('TimeStamp', 'POS_X', 'POS_Y', 'POS_Z', 'Q_W', 'Q_X', 'Q_Y', 'Q_Z')
POSE_COLUMNS = ('pos_x', 'pos_y', 'pos_z', 'q_w', 'q_x', 'q_y', 'q_z')
#: Depth PNGs: uint16 millimetres; 0 = no surface (sky), 65535 = at or beyond 65.535 m.
DEPTH_SCALE_M = 0.001
DEPTH_FAR = 65535
FORMAT_VERSION = 1
VEHICLE_NAME = 'PhysXCar'


@dataclass(frozen=True)
class SequenceMeta:
    """Provenance of a sequence (``sequence.yaml``); readers never require the file."""

    sequence_id: str = ''
    world: str = ''
    weather: WeatherParams = field(default_factory=WeatherParams)
    seed: int = 0
    rig: StereoRig = field(default_factory=StereoRig)
    rate_hz: float = 30.0
    epoch_ns: int = 0
    software_version: str = __version__
    #: digest of the simulator code that rendered it (``sim.code_digest``); '' = not recorded
    world_code: str = ''
    #: digest of the physics its weather was rendered with (``sim.code_digest``); '' = not
    #: recorded (sequences before 2026-12-21)
    weather_code: str = ''
    #: GL renderer and CPU it was rendered on (:mod:`vslam_weather_ros.render_host`); {} = not
    #: recorded (sequences before 2026-12-21)
    render_host: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_yaml_dict(self, *, frame_count: int, has_depth: bool) -> dict[str, Any]:
        return {
            'format_version': FORMAT_VERSION,
            'sequence_id': self.sequence_id,
            'world': self.world,
            'weather': self.weather.as_dict(),
            'seed': self.seed,
            'camera': self.rig.as_dict(),
            'rate_hz': self.rate_hz,
            'epoch_ns': self.epoch_ns,
            'stamp_unit': 'ns',
            'frame_count': frame_count,
            'depth': {'present': has_depth, 'encoding': 'uint16 png, millimetres, 0 = sky, '
                      '65535 = >= 65.535 m'} if has_depth else {'present': False},
            'software': {'name': 'vslam_weather_ros', 'version': self.software_version,
                         **({'world_code': self.world_code} if self.world_code else {}),
                         **({'weather_code': self.weather_code} if self.weather_code else {}),
                         **({'render_host': dict(self.render_host)} if self.render_host else {}),
                         'png_deflate': png.compressor()},  # the PNG bytes depend on it
            **({'extra': self.extra} if self.extra else {}),
        }

    @classmethod
    def from_yaml_dict(cls, data: dict[str, Any], path: Path) -> SequenceMeta:
        try:
            return cls(
                sequence_id=str(data.get('sequence_id', path.parent.name)),
                world=str(data.get('world', '')),
                weather=WeatherParams.from_mapping(data.get('weather') or {}),
                seed=int(data.get('seed', 0)),
                rig=StereoRig.from_mapping(data.get('camera') or {}),
                rate_hz=float(data.get('rate_hz', 30.0)),
                epoch_ns=int(data.get('epoch_ns', 0)),
                software_version=str((data.get('software') or {}).get('version', '')),
                world_code=str((data.get('software') or {}).get('world_code', '')),
                weather_code=str((data.get('software') or {}).get('weather_code', '')),
                render_host={str(k): str(v) for k, v in
                             ((data.get('software') or {}).get('render_host') or {}).items()},
                extra=dict(data.get('extra') or {}),
            )
        except (TypeError, ValueError, AttributeError) as err:
            raise SequenceError(f'{path}: bad sequence description: {err}') from err


@dataclass(frozen=True)
class FrameRecord:
    """One capture: stamp, image paths and ground truth; no pixels (cheap to hold for all)."""

    index: int
    stamp_ns: int
    left_path: Path
    right_path: Path
    T_ned_body: Pose  # noqa: N815 - car pose, AirSim NED
    T_ned_camera: Pose  # noqa: N815 - left camera pose (camera_info.csv)


@dataclass(frozen=True)
class Frame:
    record: FrameRecord
    left: np.ndarray
    right: np.ndarray

    @property
    def stamp_ns(self) -> int:
        return self.record.stamp_ns


# --------------------------------------------------------------------------- table parsing

@dataclass
class _Table:
    path: Path
    columns: dict[str, int]      # lower-case name -> index
    rows: list[tuple[int, list[str]]]  # (line number, fields)


def _read_table(path: Path) -> _Table:
    try:
        text = path.read_bytes().decode('utf-8-sig')
    except OSError as err:
        raise SequenceError(f'{path}: cannot read: {err.strerror}') from err
    except UnicodeDecodeError as err:
        raise SequenceError(f'{path}: not a text file ({err.reason})') from err
    lines = [(n, line.rstrip('\r')) for n, line in enumerate(text.split('\n'), start=1)]
    lines = [(n, line) for n, line in lines if line.strip()]
    if not lines:
        raise SequenceError(f'{path}: empty file (expected a header line)')
    header_no, header = lines[0]
    sep = '\t' if '\t' in header else ','
    names = [h.strip().lower() for h in header.split(sep)]
    columns: dict[str, int] = {}
    for i, name in enumerate(names):
        columns.setdefault(name, i)
    rows = []
    for n, line in lines[1:]:
        fields = [f.strip() for f in line.split(sep)]
        if len(fields) < len(names):
            raise SequenceError(
                f'{path}:{n}: malformed line: {len(fields)} fields, header has {len(names)}')
        rows.append((n, fields))
    return _Table(path, columns, rows)


def _require(table: _Table, names: Sequence[str]) -> None:
    missing = [n for n in names if n.lower() not in table.columns]
    if missing:
        raise SequenceError(f'{table.path}: header lacks column(s) {", ".join(missing)} '
                            f'(have: {", ".join(table.columns)})')


def _int_field(table: _Table, line_no: int, fields: list[str], name: str) -> int:
    raw = fields[table.columns[name]]
    try:
        return int(raw)
    except ValueError:
        try:
            value = float(raw)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or value != int(value):
            raise SequenceError(
                f'{table.path}:{line_no}: {name} {raw!r} is not an integer timestamp') from None
        return int(value)


def _pose_fields(table: _Table, line_no: int, fields: list[str]) -> Pose:
    try:
        values = [float(fields[table.columns[c]]) for c in POSE_COLUMNS]
    except ValueError as err:
        raise SequenceError(f'{table.path}:{line_no}: pose is not numeric ({err})') from err
    if not all(math.isfinite(v) for v in values):
        raise SequenceError(f'{table.path}:{line_no}: pose has NaN or infinite values')
    quat = np.array(values[3:])
    norm = float(np.linalg.norm(quat))
    if not 0.5 < norm < 1.5:
        raise SequenceError(
            f'{table.path}:{line_no}: quaternion (w x y z) has norm {norm:.3g}, expected 1')
    return Pose(np.array(values[:3]), quat_normalize(quat))


def stamp_unit_factor(stamps: Sequence[int], declared: str | None = None) -> int:
    """Nanoseconds per stored unit: 1e6 (ms), 1e3 (us) or 1 (ns); see the module docstring."""
    factors = {'ms': 1_000_000, 'us': 1_000, 'ns': 1}
    if declared:
        if declared not in factors:
            raise SequenceError(f'stamp_unit {declared!r} unknown; use ms, us or ns')
        return factors[declared]
    if len(stamps) >= 2:
        step = float(np.median(np.diff(np.asarray(stamps, dtype=np.int64))))
        if step <= 1000:
            return factors['ms']
        return factors['us'] if step < 1e6 else factors['ns']
    return factors['ms'] if stamps and abs(stamps[0]) < 1e14 else factors['ns']


def _split_images(table: _Table, line_no: int, raw: str) -> tuple[str, str]:
    names = [n.strip() for n in raw.split(';') if n.strip()]
    left = [n for n in names if 'left' in n.lower()]
    right = [n for n in names if 'right' in n.lower()]
    if len(left) == 1 and len(right) == 1:
        return left[0], right[0]
    if len(names) == 2 and not left and not right:
        return names[0], names[1]  # unnamed cameras: AirSim lists them in settings order
    raise SequenceError(f'{table.path}:{line_no}: ImageFile {raw!r} must name one left and one '
                        f'right image separated by ";"')


def _image_path(root: Path, table: _Table, line_no: int, name: str) -> Path:
    rel = Path(name.replace('\\', '/'))
    if rel.is_absolute() or '..' in rel.parts:
        raise SequenceError(f'{table.path}:{line_no}: image name {name!r} leaves the sequence')
    return root / IMAGE_DIR / rel if len(rel.parts) == 1 else root / rel


# --------------------------------------------------------------------------- reading

def read_png_rgb(path: Path) -> np.ndarray:
    """Decode a PNG to uint8 HxWx3 RGB (alpha dropped, grey expanded).

    OpenCV decodes straight to RGB (``IMREAD_COLOR_RGB``): no BGR->RGB pass, which matters
    because playback is bound by PNG decoding.
    """
    try:
        buf = np.fromfile(path, dtype=np.uint8)
    except OSError as err:
        raise SequenceError(f'{path}: cannot read image: {err.strerror}') from err
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB)
    if img is None:
        raise SequenceError(f'{path}: not a decodable image')
    return img


def encode_png_rgb(rgb: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of a uint8 HxWx3 RGB image (:mod:`.png`: libdeflate, ~3x libpng's speed)."""
    try:
        return png.encode_rgb8(rgb, level)
    except ValueError as err:
        raise SequenceError(f'PNG encoding failed: {err}') from err


def depth_to_png_mm(depth_m: np.ndarray) -> np.ndarray:
    mm = np.where(np.isfinite(depth_m), np.rint(depth_m / DEPTH_SCALE_M), 0.0)
    return np.clip(mm, 0, DEPTH_FAR).astype(np.uint16)


def depth_from_png_mm(mm: np.ndarray) -> np.ndarray:
    depth = mm.astype(np.float32) / np.float32(1.0 / DEPTH_SCALE_M)
    depth[mm == 0] = np.inf
    return depth


class NativeSequence:
    """A sequence folder opened for reading: records in memory, pixels decoded on demand."""

    def __init__(self, path: Path, records: list[FrameRecord], meta: SequenceMeta | None,
                 rig: StereoRig) -> None:
        self.path = path
        self.records = records
        self.meta = meta
        self.rig = rig

    @property
    def sequence_id(self) -> str:
        return self.meta.sequence_id if self.meta and self.meta.sequence_id else self.path.name

    @property
    def stamps_ns(self) -> np.ndarray:
        return np.array([r.stamp_ns for r in self.records], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.records)

    def read_images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        rec = self.records[index]
        return read_png_rgb(rec.left_path), read_png_rgb(rec.right_path)

    def read_depth(self, index: int) -> tuple[np.ndarray, np.ndarray] | None:
        rec = self.records[index]
        out = []
        for img in (rec.left_path, rec.right_path):
            path = self.path / DEPTH_DIR / img.name
            if not path.is_file():
                return None
            mm = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if mm is None or mm.dtype != np.uint16:
                raise SequenceError(f'{path}: expected a 16-bit depth PNG')
            out.append(depth_from_png_mm(mm))
        return out[0], out[1]

    def __getitem__(self, index: int) -> Frame:
        left, right = self.read_images(index)
        return Frame(self.records[index], left, right)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self.records)):
            yield self[i]

    def validate_images(self) -> None:
        """Decode every image and check its size against the rig (slow: a full pass)."""
        for i, rec in enumerate(self.records):
            for path in (rec.left_path, rec.right_path):
                img = read_png_rgb(path)
                if img.shape[:2] != (self.rig.height, self.rig.width):
                    raise SequenceError(
                        f'{path}: image is {img.shape[1]}x{img.shape[0]}, sequence rig is '
                        f'{self.rig.width}x{self.rig.height}')


def _read_meta(root: Path) -> tuple[SequenceMeta | None, str | None]:
    """``sequence.yaml`` as metadata plus its declared stamp unit (both None when absent)."""
    path = root / META_FILE
    if not path.is_file():
        return None, None
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise SequenceError(f'{path}: unreadable YAML: {err}') from err
    if not isinstance(data, dict):
        raise SequenceError(f'{path}: expected a mapping at top level')
    unit = data.get('stamp_unit')
    return SequenceMeta.from_yaml_dict(data, path), (str(unit) if unit else None)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image, from the PNG header when it is one (no decoding)."""
    try:
        with open(path, 'rb') as fh:
            head = fh.read(24)
    except OSError as err:
        raise SequenceError(f'{path}: cannot read image: {err.strerror}') from err
    if head[:8] == b'\x89PNG\r\n\x1a\n' and head[12:16] == b'IHDR':
        return int.from_bytes(head[16:20], 'big'), int.from_bytes(head[20:24], 'big')
    height, width = read_png_rgb(path).shape[:2]
    return width, height


def _rig_from_images(root: Path, rec: _Table) -> StereoRig:
    """No ``sequence.yaml`` (AirSim's own folders): the paper's rig at the images' size.

    The paper's 90 deg horizontal field of view with square pixels is the honest guess; the
    800x600 default would make CameraInfo lie about any other resolution.
    """
    n, fields = rec.rows[0]
    left, _ = _split_images(rec, n, fields[rec.columns['imagefile']])
    path = _image_path(root, rec, n, left)
    if not path.is_file():
        return StereoRig()  # the missing image is reported with its line below
    return StereoRig.paper(*image_size(path))


def open_sequence(path: str | os.PathLike[str], *, check_images: bool = True) -> NativeSequence:
    """Open and validate a sequence folder (fast: headers, lines, stamps, files exist).

    Raises:
        SequenceError: one line naming the file (and line) and what is wrong.
    """
    root = Path(path)
    rec_path = root / REC_FILE
    if not root.is_dir():
        raise SequenceError(f'{root}: no such sequence folder')
    if not rec_path.is_file():
        raise SequenceError(f'{root}: not a native sequence (no {REC_FILE})')
    meta, declared_unit = _read_meta(root)

    rec = _read_table(rec_path)
    _require(rec, ('TimeStamp', 'ImageFile'))
    rec_has_pose = all(c in rec.columns for c in POSE_COLUMNS)
    raw_stamps = [_int_field(rec, n, f, 'timestamp') for n, f in rec.rows]
    if not raw_stamps:
        raise SequenceError(f'{rec_path}: no frames (only a header)')
    factor = stamp_unit_factor(raw_stamps, declared_unit)
    for (n, _), prev, cur in zip(rec.rows[1:], raw_stamps, raw_stamps[1:]):
        if cur == prev:
            raise SequenceError(f'{rec_path}:{n}: duplicate timestamp {cur}')
        if cur < prev:
            raise SequenceError(f'{rec_path}:{n}: timestamp {cur} goes back (previous {prev})')

    camera_poses: dict[int, Pose] = {}
    cam_path = root / CAMERA_FILE
    if cam_path.is_file():
        cam = _read_table(cam_path)
        _require(cam, CAMERA_COLUMNS)
        for n, fields in cam.rows:
            stamp = _int_field(cam, n, fields, 'timestamp')
            if stamp in camera_poses:
                raise SequenceError(f'{cam_path}:{n}: duplicate timestamp {stamp}')
            camera_poses[stamp] = _pose_fields(cam, n, fields)
    elif not rec_has_pose:
        raise SequenceError(f'{root}: no ground truth ({CAMERA_FILE} missing and {REC_FILE} '
                            f'has no POS_X..Q_Z columns)')

    rig = meta.rig if meta else _rig_from_images(root, rec)
    mount = rig.mount_ned('left')
    records: list[FrameRecord] = []
    for index, ((n, fields), stamp) in enumerate(zip(rec.rows, raw_stamps)):
        left_name, right_name = _split_images(rec, n, fields[rec.columns['imagefile']])
        left = _image_path(root, rec, n, left_name)
        right = _image_path(root, rec, n, right_name)
        if check_images:
            for img in (left, right):
                if not img.is_file():
                    raise SequenceError(f'{rec_path}:{n}: image {img} is missing')
        cam_pose = camera_poses.get(stamp)
        if cam_path.is_file() and cam_pose is None:
            raise SequenceError(f'{cam_path}: no pose for timestamp {stamp} ({rec_path}:{n})')
        body = _pose_fields(rec, n, fields) if rec_has_pose else camera_to_body(cam_pose, mount)
        if cam_pose is None:
            cam_pose = body_to_camera(body, mount)
        records.append(FrameRecord(index, stamp * factor, left, right, body, cam_pose))
    return NativeSequence(root, records, meta, rig)


# --------------------------------------------------------------------------- writing

def _fmt(x: float) -> str:
    return repr(float(x))  # shortest text that reads back to the same double


def _pose_text(pose: Pose, sep: str) -> str:
    return sep.join(_fmt(v) for v in (*pose.position, *pose.quat_wxyz))


def image_name(camera: str, stamp_ns: int) -> str:
    return f'{CAMERA_PREFIX[camera]}_{stamp_ns}.png'


@dataclass
class _Pending:
    stamp_ns: int
    T_ned_body: Pose  # noqa: N815
    futures: list[Future[None]]


class SequenceWriter:
    """Write a sequence; context manager (``close`` on success, ``abort`` on exception).

    Args:
        path: final folder. It must not exist unless ``overwrite``; it is replaced only after
            the new sequence is complete.
        meta: provenance written to ``sequence.yaml``; ``meta.rig`` sets the image size.
        png_level: zlib level 0-9; 1 is ~2x faster than 3 for ~10 % more bytes.
        write_depth: also write ``depth/`` (uint16 mm) when depth is passed to :meth:`write`.
        workers: PNG encoder threads (OpenCV releases the GIL while encoding).
        atomic: write into a hidden temp folder and rename on close (generation); False writes
            in place into a new folder, each line appended once its images are on disk (recorder).
    """

    def __init__(self, path: str | os.PathLike[str], *, meta: SequenceMeta,
                 overwrite: bool = False, png_level: int = 1, write_depth: bool = False,
                 workers: int = 2, atomic: bool = True) -> None:
        self.path = Path(path)
        self.meta = meta
        self.png_level = int(png_level)
        self.write_depth = write_depth
        self.atomic = atomic
        self._overwrite = overwrite
        if not 0 <= self.png_level <= 9:
            raise SequenceError(f'png_level {png_level} outside 0..9')
        if self.path.exists() and not (overwrite and atomic):
            raise SequenceError(f'{self.path} already exists; refusing to overwrite '
                                f'(choose another --out or pass --overwrite)')
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SequenceError(f'{parent}: cannot create output folder: {err.strerror}') from err
        if not os.access(parent, os.W_OK):
            raise SequenceError(f'{parent}: output folder is not writable')
        self.work_dir = (parent / f'.{self.path.name}.partial-{os.getpid()}' if atomic
                         else self.path)
        if atomic and self.work_dir.exists():
            shutil.rmtree(self.work_dir)
        try:
            (self.work_dir / IMAGE_DIR).mkdir(parents=True)
            if write_depth:
                (self.work_dir / DEPTH_DIR).mkdir()
            self._pool = ThreadPoolExecutor(max_workers=max(1, workers),
                                            thread_name_prefix='png-encode')
            self._pending: list[_Pending] = []
            self._lock = threading.Lock()
            self._rec = open(self.work_dir / REC_FILE, 'w', newline='\n')
            self._cam = open(self.work_dir / CAMERA_FILE, 'w', newline='\n')
            self._rec.write('\t'.join(REC_COLUMNS) + '\n')
            self._cam.write(','.join(CAMERA_COLUMNS) + '\n')
            self._rec.flush()
            self._cam.flush()
            # The rig is known now: a recording killed before close() must still say its size.
            self._write_meta(frame_count=0)
            self.frame_count = 0
            self._last_stamp: int | None = None
            self._max_pending = 4 * max(1, workers)
            self._closed = False
        except BaseException:
            # Interrupted (Ctrl-C/SIGTERM) or failed before __enter__: no __exit__ will
            # drop the temp folder, so do it here.
            if atomic:
                shutil.rmtree(self.work_dir, ignore_errors=True)
            raise

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _encode_to(self, path: Path, image: np.ndarray, depth: bool) -> None:
        if depth:
            data = png.encode_grey16(depth_to_png_mm(image), self.png_level)
        else:
            data = encode_png_rgb(image, self.png_level)
        self._store(path, data)

    @staticmethod
    def _store(path: Path, data: bytes) -> None:
        tmp = path.with_name(path.name + '.tmp')
        tmp.write_bytes(data)
        os.replace(tmp, path)

    def _check_stamp(self, stamp_ns: int) -> int:
        if self._closed:
            raise SequenceError(f'{self.path}: writer is closed')
        stamp_ns = int(stamp_ns)
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            raise SequenceError(f'{self.path}: stamp {stamp_ns} not after {self._last_stamp}')
        return stamp_ns

    def _queue(self, stamp_ns: int, T_ned_body: Pose,  # noqa: N803
               futures: list[Future[None]]) -> None:
        self._last_stamp = stamp_ns
        # One canonical unit quaternion (w >= 0) before anything derives from it: the camera
        # pose of camera_info.csv then comes out the same whether the input was normalised
        # upstream (a bag round trip) or not, bit for bit.
        body = Pose(np.asarray(T_ned_body.position, dtype=float),
                    quat_normalize(T_ned_body.quat_wxyz))
        self._pending.append(_Pending(stamp_ns, body, futures))
        self.frame_count += 1
        self._flush_done(block=len(self._pending) > self._max_pending)

    def write_encoded(self, stamp_ns: int, left_png: bytes, right_png: bytes,
                      T_ned_body: Pose, left_depth_png: bytes | None = None,  # noqa: N803
                      right_depth_png: bytes | None = None) -> None:
        """Queue one stereo frame whose PNGs were encoded elsewhere (camera processes).

        The bytes must be PNGs of the rig's size (RGB8; depth uint16 mm), e.g. from
        :func:`encode_png_rgb`; they are stored as given, with the same ordering and
        atomicity as :meth:`write`.
        """
        stamp_ns = self._check_stamp(stamp_ns)
        jobs = [(self.work_dir / IMAGE_DIR / image_name('left', stamp_ns), left_png),
                (self.work_dir / IMAGE_DIR / image_name('right', stamp_ns), right_png)]
        if self.write_depth and left_depth_png is not None and right_depth_png is not None:
            jobs += [(self.work_dir / DEPTH_DIR / image_name('left', stamp_ns), left_depth_png),
                     (self.work_dir / DEPTH_DIR / image_name('right', stamp_ns),
                      right_depth_png)]
        for _, data in jobs:
            if bytes(data[:8]) != png.PNG_SIGNATURE:
                raise SequenceError(f'{self.path}: write_encoded got bytes that are not a PNG')
        self._queue(stamp_ns, T_ned_body, [self._pool.submit(self._store, *job) for job in jobs])

    def write(self, stamp_ns: int, left_rgb: np.ndarray, right_rgb: np.ndarray,
              T_ned_body: Pose, left_depth_m: np.ndarray | None = None,  # noqa: N803
              right_depth_m: np.ndarray | None = None) -> None:
        """Queue one stereo frame; arrays are copied, so callers may reuse their buffers."""
        stamp_ns = self._check_stamp(stamp_ns)
        shape = (self.meta.rig.height, self.meta.rig.width, 3)
        for name, img in (('left', left_rgb), ('right', right_rgb)):
            if img.shape != shape or img.dtype != np.uint8:
                raise SequenceError(f'{self.path}: {name} image is {img.shape} {img.dtype}, '
                                    f'expected {shape} uint8')
        jobs: list[tuple[Path, np.ndarray, bool]] = [
            (self.work_dir / IMAGE_DIR / image_name('left', stamp_ns), left_rgb.copy(), False),
            (self.work_dir / IMAGE_DIR / image_name('right', stamp_ns), right_rgb.copy(), False),
        ]
        if self.write_depth and left_depth_m is not None and right_depth_m is not None:
            for cam, depth in (('left', left_depth_m), ('right', right_depth_m)):
                jobs.append((self.work_dir / DEPTH_DIR / image_name(cam, stamp_ns),
                             np.array(depth, copy=True), True))
        self._queue(stamp_ns, T_ned_body, [self._pool.submit(self._encode_to, *job)
                                           for job in jobs])

    def _flush_done(self, *, block: bool) -> None:
        """Append lines, in order, for frames whose files are all on disk."""
        while self._pending:
            head = self._pending[0]
            if not block and not all(f.done() for f in head.futures):
                break
            for fut in head.futures:
                fut.result()  # re-raises encoder errors
            self._write_lines(head)
            self._pending.pop(0)
            block = len(self._pending) > self._max_pending
        self._rec.flush()
        self._cam.flush()

    def _write_lines(self, item: _Pending) -> None:
        names = f'{image_name("left", item.stamp_ns)};{image_name("right", item.stamp_ns)}'
        body = item.T_ned_body
        cam = body_to_camera(body, self.meta.rig.mount_ned('left'))
        self._rec.write(f'{VEHICLE_NAME}\t{item.stamp_ns}\t{_pose_text(body, chr(9))}\t{names}\n')
        self._cam.write(f'{item.stamp_ns},{_pose_text(cam, ",")}\n')

    def _write_meta(self, *, frame_count: int) -> None:
        meta = self.meta.to_yaml_dict(frame_count=frame_count, has_depth=self.write_depth)
        tmp = self.work_dir / (META_FILE + '.tmp')
        tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
        os.replace(tmp, self.work_dir / META_FILE)

    def close(self) -> Path:
        """Finish every image, write ``sequence.yaml`` and move the folder into place."""
        if self._closed:
            return self.path
        try:
            while self._pending:
                self._flush_done(block=True)
        except BaseException:
            self.abort()
            raise
        self._pool.shutdown(wait=True)
        self._rec.close()
        self._cam.close()
        self._write_meta(frame_count=self.frame_count)
        self._closed = True
        if self.atomic:
            old = None
            if self.path.exists():
                old = self.path.parent / f'.{self.path.name}.old-{os.getpid()}'
                os.replace(self.path, old)
            os.replace(self.work_dir, self.path)
            if old is not None:
                shutil.rmtree(old)
        return self.path

    def abort(self) -> None:
        """Stop and drop the temporary folder (atomic) or keep what is complete (in place)."""
        if self._closed:
            return
        self._closed = True
        for item in self._pending:
            for fut in item.futures:
                fut.cancel()
        self._pool.shutdown(wait=True)
        if not self.atomic:
            for item in self._pending:
                if all(f.done() and not f.cancelled() and f.exception() is None
                       for f in item.futures):
                    self._write_lines(item)
                else:
                    break
        self._pending.clear()
        self._rec.close()
        self._cam.close()
        if self.atomic:
            shutil.rmtree(self.work_dir, ignore_errors=True)


def meta_dict(meta: SequenceMeta) -> dict[str, Any]:
    """Plain-dict view (for logs and JSON reports)."""
    out = asdict(meta)
    out['weather'] = meta.weather.as_dict()
    return out
