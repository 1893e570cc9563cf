"""EuRoC MAV-style stereo folders, the layout ORB-SLAM3's ``stereo_euroc`` example reads.

Layout written (``<out>`` is what ``stereo_euroc``'s ``path_to_sequence_folder`` points at)::

    <out>/mav0/cam0/data/<stamp_ns>.png   left  (colour PNG; cv::imread -> BGR: Camera.RGB: 0)
    <out>/mav0/cam0/data.csv              #timestamp [ns],filename
    <out>/mav0/cam0/sensor.yaml           T_BS, rate_hz, resolution, pinhole intrinsics, D = 0
    <out>/mav0/cam1/...                   right
    <out>/mav0/state_groundtruth_estimate0/data.csv   EuRoC ground truth (p, q, v = b = 0)
    <out>/timestamps.txt                  ORB-SLAM3's times file: one stamp (ns) per line
    <out>/orbslam3_stereo.yaml            ORB-SLAM3 settings (File.version 1.0) for this rig

Frames: the body ``B`` is ``base_link`` (REP-103 FLU), the ground-truth world ``R`` is ``map``;
each camera's ``T_BS`` is ``base_link`` -> its optical frame (x right, y down, z forward).
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil

import numpy as np

from vslam_weather_ros.camera import CAMERAS, StereoRig
from vslam_weather_ros.formats.native import encode_png_rgb
from vslam_weather_ros.frames import base_to_optical, Pose
import yaml

CAM_DIR = {'left': 'cam0', 'right': 'cam1'}
GT_HEADER = ('#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], '
             'q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], '
             'b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], '
             'b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]')


def sensor_yaml(rig: StereoRig, camera: str, rate_hz: float) -> str:
    """``sensor.yaml`` of one camera, in the EuRoC dataset's own field names."""
    T_bs = base_to_optical(rig.mount_ned(camera)).matrix()  # noqa: N806
    data = {
        'sensor_type': 'camera',
        'comment': f'vslam_weather_ros {camera} camera (rectified, undistorted)',
        'T_BS': {'cols': 4, 'rows': 4, 'data': [round(float(v), 12) for v in T_bs.ravel()]},
        'rate_hz': float(rate_hz),
        'resolution': [int(rig.width), int(rig.height)],
        'camera_model': 'pinhole',
        'intrinsics': [float(rig.fx), float(rig.fy), float(rig.cx), float(rig.cy)],
        'distortion_model': 'radial-tangential',
        'distortion_coefficients': [0.0, 0.0, 0.0, 0.0],
    }
    return '# General sensor definitions.\n' + yaml.safe_dump(data, sort_keys=False)


def orbslam3_settings(rig: StereoRig, rate_hz: float, *, loop_closing: bool = True) -> str:
    """ORB-SLAM3 stereo settings (``File.version: "1.0"``) for the rectified pair.

    ``PinHole`` with both cameras and ``Stereo.T_c1_c2`` (the right camera in the left camera's
    frame: a pure +x baseline), as ORB-SLAM3's own EuRoC.yaml: its ``Rectified`` type would
    skip the (identity) rectification maps, but stock ORB-SLAM3 1.0 crashes printing the
    settings of a ``Rectified`` stereo pair (UZ-SLAMLab/ORB_SLAM3 issues #507, #677, PR #876).
    ``Stereo.ThDepth`` is in baselines (40 x 0.52 m ~ 21 m close/far threshold).
    ``loop_closing=False`` writes ``loopClosing: 0`` (ORB-SLAM3 1.0 then runs no loop or map
    merge detection: tracking and local mapping only).
    """
    cams = ''.join(
        f'Camera{i}.fx: {rig.fx:.1f}\nCamera{i}.fy: {rig.fy:.1f}\n'
        f'Camera{i}.cx: {rig.cx:.1f}\nCamera{i}.cy: {rig.cy:.1f}\n'
        f'Camera{i}.k1: 0.0\nCamera{i}.k2: 0.0\nCamera{i}.p1: 0.0\nCamera{i}.p2: 0.0\n\n'
        for i in (1, 2))
    b = rig.baseline_m
    return (
        '%YAML:1.0\n\n'
        '# ORB-SLAM3 settings for a vslam_weather_ros EuRoC export (rectified stereo).\n'
        'File.version: "1.0"\n\nCamera.type: "PinHole"\n\n' + cams +
        f'Camera.width: {rig.width}\nCamera.height: {rig.height}\n'
        # 0 = BGR: ORB-SLAM3's examples load the PNGs with cv::imread, which returns BGR, and
        # Tracking converts with BGR2GRAY only when Camera.RGB is 0.
        f'Camera.fps: {int(round(rate_hz))}\nCamera.RGB: 0\n\n'
        'Stereo.ThDepth: 40.0\n'
        'Stereo.T_c1_c2: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: f\n'
        f'  data: [1.0, 0.0, 0.0, {b:.6f}, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, '
        '0.0, 0.0, 0.0, 1.0]\n\n'
        'ORBextractor.nFeatures: 1200\nORBextractor.scaleFactor: 1.2\n'
        'ORBextractor.nLevels: 8\nORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n\n'
        'Viewer.KeyFrameSize: 0.05\nViewer.KeyFrameLineWidth: 1.0\nViewer.GraphLineWidth: 0.9\n'
        'Viewer.PointSize: 2.0\nViewer.CameraSize: 0.08\nViewer.CameraLineWidth: 3.0\n'
        'Viewer.ViewpointX: 0.0\nViewer.ViewpointY: -0.7\nViewer.ViewpointZ: -1.8\n'
        'Viewer.ViewpointF: 500.0\n'
        + ('' if loop_closing else '\nloopClosing: 0\n'))


class EurocWriter:
    """Write an EuRoC folder into ``work_dir`` (the caller renames it into place).

    Images either arrive as PNG files to copy (native input: no re-encode, bit-exact) or as
    RGB arrays to encode.
    """

    def __init__(self, work_dir: Path, rig: StereoRig, rate_hz: float) -> None:
        self.root = Path(work_dir)
        self.rig = rig
        self.rate_hz = rate_hz
        mav = self.root / 'mav0'
        self._csv = {}
        for cam in CAMERAS:
            cam_dir = mav / CAM_DIR[cam]
            (cam_dir / 'data').mkdir(parents=True)
            (cam_dir / 'sensor.yaml').write_text(sensor_yaml(rig, cam, rate_hz))
            self._csv[cam] = open(cam_dir / 'data.csv', 'w', newline='\n')
            self._csv[cam].write('#timestamp [ns],filename\n')
        gt_dir = mav / 'state_groundtruth_estimate0'
        gt_dir.mkdir(parents=True)
        self._gt = open(gt_dir / 'data.csv', 'w', newline='\n')
        self._gt.write(GT_HEADER + '\n')
        self._times = open(self.root / 'timestamps.txt', 'w', newline='\n')
        (self.root / 'orbslam3_stereo.yaml').write_text(orbslam3_settings(rig, rate_hz))
        self.count = 0

    def image_path(self, camera: str, stamp_ns: int) -> Path:
        return self.root / 'mav0' / CAM_DIR[camera] / 'data' / f'{int(stamp_ns)}.png'

    def add(self, stamp_ns: int, T_map_base: Pose, *,  # noqa: N803
            png_paths: tuple[Path, Path] | None = None,
            rgb: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        stamp_ns = int(stamp_ns)
        for i, cam in enumerate(CAMERAS):
            dst = self.image_path(cam, stamp_ns)
            if png_paths is not None:
                _link_or_copy(png_paths[i], dst)
            else:
                assert rgb is not None
                dst.write_bytes(encode_png_rgb(rgb[i], 1))
            self._csv[cam].write(f'{stamp_ns},{stamp_ns}.png\n')
        p, q = T_map_base.position, T_map_base.quat_wxyz
        values = [*p, *q] + [0.0] * 9
        self._gt.write(f'{stamp_ns},' + ','.join(repr(float(v)) for v in values) + '\n')
        self._times.write(f'{stamp_ns}\n')
        self.count += 1

    def close(self) -> None:
        for f in (*self._csv.values(), self._gt, self._times):
            f.close()


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard link when on one filesystem (instant, no extra space), else copy the bytes."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
