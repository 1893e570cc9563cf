"""A baseline stereo visual odometry: keyframe-based, OpenCV only, honest about losing track.

Per frame (left/right rectified RGB, one :class:`StereoRig`):

1. **Keyframe**: corners (Shi-Tomasi, spread by a minimum distance) in the left image; each is
   matched into the right image by pyramidal KLT started at the same pixel, kept only when the
   match stays on its row (rectified pair), has positive disparity and passes a right->left
   check; depth ``z = fx B / d`` gives 3-D points in the keyframe's optical frame.
2. **Tracking**: the keyframe's points are followed from frame to frame in the left image by
   KLT with a forward-backward check; ``solvePnPRansac`` + Levenberg-Marquardt refinement on the
   inliers gives the camera pose relative to the keyframe.  Poses are chained through keyframes
   only (not frame to frame), which keeps drift low while the car moves slowly.
3. **New keyframe** when the inliers fall below ``keyframe_min_inliers`` or the share of
   surviving tracks below ``keyframe_min_track_ratio``.
4. **Lost** when PnP fails (too few tracks or inliers, or an implausible jump): the frame gets
   *no pose* (the evaluation counts it as a gap), and the next frame starts a fresh keyframe
   from the constant-velocity prediction.  Nothing is interpolated or invented.

The output is ``T_map_base`` (REP-103 FLU), with ``map`` the car pose at the first frame, so it
compares directly with the ground truth of a sequence that starts at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
import enum
from pathlib import Path
import time
from typing import Any, Callable, Iterable, Mapping

import cv2
import numpy as np

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.frames import base_to_optical, Pose


class TrackStatus(str, enum.Enum):
    """What happened to a frame; ``LOST`` frames carry no pose."""

    INITIALIZED = 'initialized'
    TRACKING = 'tracking'
    KEYFRAME = 'keyframe'
    LOST = 'lost'


@dataclass(frozen=True)
class StereoVoConfig:
    """Tuning of the VO; the defaults suit the paper's 800x600 rig and its half-size version.

    Pixel quantities are for the image as given (they are not rescaled with resolution).
    """

    max_features: int = 1500
    quality_level: float = 0.001
    min_distance_px: int = 5
    klt_window_px: int = 21
    klt_levels: int = 3
    max_row_error_px: float = 1.0
    min_disparity_px: float = 0.5
    max_depth_m: float = 120.0
    fb_max_error_px: float = 1.0
    ransac_reprojection_px: float = 1.5
    ransac_iterations: int = 200
    min_inliers: int = 12
    keyframe_min_inliers: int = 150
    keyframe_min_track_ratio: float = 0.5
    max_step_m: float = 5.0

    def __post_init__(self) -> None:
        checks = {
            'max_features': self.max_features >= 20,
            'quality_level': 0 < self.quality_level < 1,
            'min_distance_px': self.min_distance_px >= 1,
            'klt_window_px': self.klt_window_px >= 5,
            'klt_levels': 0 <= self.klt_levels <= 6,
            'max_row_error_px': self.max_row_error_px > 0,
            'min_disparity_px': self.min_disparity_px > 0,
            'max_depth_m': self.max_depth_m > 0,
            'fb_max_error_px': self.fb_max_error_px > 0,
            'ransac_reprojection_px': self.ransac_reprojection_px > 0,
            'ransac_iterations': self.ransac_iterations >= 10,
            'min_inliers': self.min_inliers >= 6,
            'keyframe_min_inliers': self.keyframe_min_inliers >= self.min_inliers,
            'keyframe_min_track_ratio': 0 <= self.keyframe_min_track_ratio < 1,
            'max_step_m': self.max_step_m > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ParameterError(f'stereo_vo parameter {name}={getattr(self, name)!r} is '
                                     f'out of range')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> StereoVoConfig:
        """Build from ROS parameters / YAML; unknown names are an error (typos must not pass)."""
        names = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ParameterError(f'unknown stereo_vo parameter {unknown[0]!r}; known: '
                                 f'{", ".join(sorted(names))}')
        typed: dict[str, Any] = {}
        for name, value in values.items():
            kind = int if names[name] in ('int', int) else float
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f'stereo_vo parameter {name}={value!r} must be a number')
            if kind is int and float(value) != int(value):
                raise ParameterError(f'stereo_vo parameter {name}={value!r} must be an integer')
            typed[name] = kind(value)
        return cls(**typed)


@dataclass(frozen=True)
class VoFrameResult:
    """Outcome of one frame. ``T_map_base`` is None exactly when ``status`` is LOST."""

    stamp_ns: int
    status: TrackStatus
    T_map_base: Pose | None  # noqa: N815
    tracked: int
    inliers: int
    keyframe_points: int
    elapsed_s: float


@dataclass
class _Keyframe:
    T_map_cam: np.ndarray  # noqa: N815 - 4x4, optical frame of the left camera
    points_cam: np.ndarray  # (M, 3) in the keyframe's optical frame
    pixels: np.ndarray  # (M, 2) current (last tracked) left pixels, float32
    alive: np.ndarray  # (M,) bool
    initial: int


@dataclass
class VoStats:
    frames: int = 0
    lost: int = 0
    keyframes: int = 0
    reinitializations: int = 0
    inliers: list[int] = field(default_factory=list)
    elapsed_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {'frames': self.frames, 'lost': self.lost, 'keyframes': self.keyframes,
                'reinitializations': self.reinitializations,
                'mean_inliers': float(np.mean(self.inliers)) if self.inliers else 0.0,
                'ms_per_frame': 1e3 * self.elapsed_s / self.frames if self.frames else 0.0}


def _to_gray(rgb: np.ndarray) -> np.ndarray:
    if rgb.ndim == 2:
        return rgb
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _se3(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(rvec)[0]
    out[:3, 3] = tvec.reshape(3)
    return out


class StereoVO:
    """Feed stereo pairs in time order to :meth:`process`; used offline and in the node."""

    def __init__(self, rig: StereoRig, config: StereoVoConfig | None = None) -> None:
        self.rig = rig
        self.config = config or StereoVoConfig()
        self.K = rig.K.astype(np.float64)
        T_base_opt = base_to_optical(rig.mount_ned('left')).matrix()  # noqa: N806
        self._T_base_opt = T_base_opt
        self._T_opt_base = np.linalg.inv(T_base_opt)
        self._kf: _Keyframe | None = None
        self._prev_gray: np.ndarray | None = None
        self._T_map_cam_last: np.ndarray | None = None
        self._velocity = np.eye(4)  # last inter-frame camera motion, T_prev_cur
        self._lost_last = False
        self.stats = VoStats()
        c = self.config
        self._klt = dict(winSize=(c.klt_window_px, c.klt_window_px), maxLevel=c.klt_levels,
                         criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))

    # ---------------------------------------------------------------------------------------
    def process(self, stamp_ns: int, left_rgb: np.ndarray,
                right_rgb: np.ndarray) -> VoFrameResult:
        start = time.perf_counter()
        shape = (self.rig.height, self.rig.width)
        if left_rgb.shape[:2] != shape or right_rgb.shape[:2] != shape:
            raise ParameterError(
                f'stereo_vo: image {left_rgb.shape[1]}x{left_rgb.shape[0]} does not match the '
                f'rig {self.rig.width}x{self.rig.height}')
        left, right = _to_gray(left_rgb), _to_gray(right_rgb)
        if self._kf is None:
            result = self._start(stamp_ns, left, right, start)
        else:
            result = self._track(stamp_ns, left, right, start)
        self._prev_gray = left
        self.stats.frames += 1
        self.stats.elapsed_s += result.elapsed_s
        return result

    def _pose_of(self, T_map_cam: np.ndarray) -> Pose:  # noqa: N803
        # map := base_link at the first frame, so T_map_base = T_base_opt T_cam0_cam T_opt_base
        return Pose.from_matrix(self._T_base_opt @ T_map_cam @ self._T_opt_base)

    def _start(self, stamp_ns: int, left: np.ndarray, right: np.ndarray,
               start: float) -> VoFrameResult:
        """First frame or re-initialisation after a loss (pose = constant-velocity guess)."""
        first = self._T_map_cam_last is None
        T_map_cam = np.eye(4) if first else self._T_map_cam_last @ self._velocity  # noqa: N806
        kf = self._make_keyframe(left, right, T_map_cam)
        if kf is None:
            self.stats.lost += 1
            self._lost_last = True
            if not first:
                self._T_map_cam_last = T_map_cam  # keep dead-reckoning through the gap
            return VoFrameResult(stamp_ns, TrackStatus.LOST, None, 0, 0, 0,
                                 time.perf_counter() - start)
        self._kf = kf
        self._T_map_cam_last = T_map_cam
        self.stats.keyframes += 1
        if not first:
            self.stats.reinitializations += 1
        self._lost_last = False
        return VoFrameResult(stamp_ns, TrackStatus.INITIALIZED, self._pose_of(T_map_cam),
                             kf.initial, kf.initial, kf.initial, time.perf_counter() - start)

    def _make_keyframe(self, left: np.ndarray, right: np.ndarray,
                       T_map_cam: np.ndarray) -> _Keyframe | None:  # noqa: N803
        c = self.config
        corners = cv2.goodFeaturesToTrack(left, maxCorners=c.max_features,
                                          qualityLevel=c.quality_level,
                                          minDistance=c.min_distance_px, blockSize=5)
        if corners is None or len(corners) < c.min_inliers:
            return None
        pts_l = corners.reshape(-1, 2).astype(np.float32)
        pts_r, ok, _ = cv2.calcOpticalFlowPyrLK(left, right, pts_l, pts_l.copy(), **self._klt,
                                                flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        back, ok_b, _ = cv2.calcOpticalFlowPyrLK(right, left, pts_r, pts_l.copy(), **self._klt,
                                                 flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        disparity = pts_l[:, 0] - pts_r[:, 0]
        good = ((ok.reshape(-1) == 1) & (ok_b.reshape(-1) == 1)
                & (np.abs(pts_l[:, 1] - pts_r[:, 1]) <= c.max_row_error_px)
                & (np.linalg.norm(back - pts_l, axis=1) <= c.fb_max_error_px)
                & (disparity >= c.min_disparity_px))
        z = self.rig.fx * self.rig.baseline_m / np.maximum(disparity, 1e-6)
        good &= z <= c.max_depth_m
        if good.sum() < c.min_inliers:
            return None
        u, v, z = pts_l[good, 0], pts_l[good, 1], z[good]
        points = np.column_stack([(u - self.rig.cx) * z / self.rig.fx,
                                  (v - self.rig.cy) * z / self.rig.fy, z])
        return _Keyframe(T_map_cam, points, pts_l[good].copy(), np.ones(len(z), dtype=bool),
                         int(good.sum()))

    def _track(self, stamp_ns: int, left: np.ndarray, right: np.ndarray,
               start: float) -> VoFrameResult:
        c = self.config
        kf = self._kf
        assert kf is not None and self._prev_gray is not None
        idx = np.nonzero(kf.alive)[0]
        prev = kf.pixels[idx]
        cur, ok, _ = cv2.calcOpticalFlowPyrLK(self._prev_gray, left, prev, None, **self._klt)
        back, ok_b, _ = cv2.calcOpticalFlowPyrLK(left, self._prev_gray, cur, None, **self._klt)
        good = ((ok.reshape(-1) == 1) & (ok_b.reshape(-1) == 1)
                & (np.linalg.norm(back - prev, axis=1) <= c.fb_max_error_px)
                & (cur[:, 0] >= 0) & (cur[:, 0] < self.rig.width)
                & (cur[:, 1] >= 0) & (cur[:, 1] < self.rig.height))
        kf.alive[idx[~good]] = False
        kf.pixels[idx[good]] = cur[good]
        idx = idx[good]
        tracked = len(idx)
        T_cam_kf = self._solve_pnp(kf.points_cam[idx], kf.pixels[idx])  # noqa: N806
        if T_cam_kf is None:
            return self._lose(stamp_ns, tracked, start)
        T_map_cam_new, inliers = T_cam_kf  # noqa: N806
        step = np.linalg.norm(T_map_cam_new[:3, 3] - self._T_map_cam_last[:3, 3])
        if step > c.max_step_m:
            return self._lose(stamp_ns, tracked, start)
        self._velocity = np.linalg.inv(self._T_map_cam_last) @ T_map_cam_new
        self._T_map_cam_last = T_map_cam_new
        self.stats.inliers.append(inliers)
        status = TrackStatus.TRACKING
        if inliers < c.keyframe_min_inliers or tracked < c.keyframe_min_track_ratio * kf.initial:
            new_kf = self._make_keyframe(left, right, T_map_cam_new)
            if new_kf is not None:
                self._kf = new_kf
                self.stats.keyframes += 1
                status = TrackStatus.KEYFRAME
        return VoFrameResult(stamp_ns, status, self._pose_of(T_map_cam_new), tracked, inliers,
                             self._kf.initial, time.perf_counter() - start)

    def _solve_pnp(self, points: np.ndarray,
                   pixels: np.ndarray) -> tuple[np.ndarray, int] | None:
        """Pose of the current camera in the map, from keyframe points, or None."""
        c = self.config
        kf = self._kf
        assert kf is not None and self._T_map_cam_last is not None
        if len(points) < c.min_inliers:
            return None
        # Start from the constant-velocity prediction, expressed relative to the keyframe.
        guess = np.linalg.inv(self._T_map_cam_last @ self._velocity) @ kf.T_map_cam
        rvec0 = cv2.Rodrigues(guess[:3, :3])[0]
        tvec0 = guess[:3, 3].reshape(3, 1).copy()
        obj = points.astype(np.float64)
        img = pixels.astype(np.float64)
        try:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                obj, img, self.K, None, rvec0, tvec0, useExtrinsicGuess=True,
                iterationsCount=c.ransac_iterations, reprojectionError=c.ransac_reprojection_px,
                confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        except cv2.error:
            return None
        if not ok or inl is None or len(inl) < c.min_inliers:
            return None
        inl = inl.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T_cam_kf = _se3(rvec, tvec)  # noqa: N806 - maps keyframe-frame points into the camera
        return kf.T_map_cam @ np.linalg.inv(T_cam_kf), int(len(inl))

    def _lose(self, stamp_ns: int, tracked: int, start: float) -> VoFrameResult:
        """No pose for this frame; the next frame re-initialises from the motion model."""
        self.stats.lost += 1
        assert self._T_map_cam_last is not None
        # Count the lost frame's motion, so the restart guess is where the car should be now.
        self._T_map_cam_last = self._T_map_cam_last @ self._velocity
        self._kf = None
        self._lost_last = True
        return VoFrameResult(stamp_ns, TrackStatus.LOST, None, tracked, 0, 0,
                             time.perf_counter() - start)


# --------------------------------------------------------------------------------------------
# offline mode

@dataclass(frozen=True)
class OfflineRun:
    """Per-frame results of a run over a sequence; poses of non-lost frames as a trajectory."""

    results: tuple[VoFrameResult, ...]
    stats: dict[str, Any]

    def trajectory(self):  # noqa: ANN201 - Trajectory (import kept local: evaluation is optional)
        from vslam_weather_ros.evaluation.trajectory import Trajectory

        posed = [r for r in self.results if r.T_map_base is not None]
        return Trajectory(np.array([r.stamp_ns for r in posed], dtype=np.int64),
                          np.array([r.T_map_base.position for r in posed]).reshape(-1, 3),
                          np.array([r.T_map_base.quat_wxyz for r in posed]).reshape(-1, 4),
                          source='stereo_vo')


def run_frames(rig: StereoRig, frames: Iterable[tuple[int, np.ndarray, np.ndarray]],
               config: StereoVoConfig | None = None,
               on_frame: Callable[[VoFrameResult], None] | None = None) -> OfflineRun:
    """Run the VO over ``(stamp_ns, left_rgb, right_rgb)`` tuples without any DDS."""
    vo = StereoVO(rig, config)
    results = []
    for stamp_ns, left, right in frames:
        res = vo.process(stamp_ns, left, right)
        results.append(res)
        if on_frame is not None:
            on_frame(res)
    return OfflineRun(tuple(results), vo.stats.as_dict())


def run_sequence(path: str, config: StereoVoConfig | None = None, *,
                 max_frames: int | None = None,
                 on_frame: Callable[[VoFrameResult], None] | None = None) -> OfflineRun:
    """Offline mode over a native sequence folder (images decoded one pair at a time)."""
    from vslam_weather_ros.formats.native import open_sequence

    seq = open_sequence(path)
    count = len(seq) if max_frames is None else min(len(seq), max_frames)

    def frames() -> Iterable[tuple[int, np.ndarray, np.ndarray]]:
        for i in range(count):
            left, right = seq.read_images(i)
            yield seq.records[i].stamp_ns, left, right

    return run_frames(seq.rig, frames(), config, on_frame)


def config_from_yaml(path: str) -> StereoVoConfig:
    """VO parameters from a ``config/stereo_vo.yaml``-style file (node-only keys ignored).

    The offline runs (``stereo_vo --path``, ``sweep --vo-params``) read the same file the node
    gets with ``--params-file``, so one tuning serves both.
    """
    import yaml

    try:
        params = dict(yaml.safe_load(Path(path).read_text())['stereo_vo']['ros__parameters'])
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise ParameterError(f'--vo-params {path}: need a stereo_vo.yaml-style file '
                             f'(stereo_vo: ros__parameters: ...): {err}') from err
    names = {f.name for f in fields(StereoVoConfig)}
    return StereoVoConfig.from_mapping({k: v for k, v in params.items() if k in names})
