"""EuRoC folders (as ORB-SLAM3's stereo_euroc reads them) and TUM ground truth."""

from __future__ import annotations

import csv
from pathlib import Path
from test.helpers import make_native_sequence

import cv2
import numpy as np
import pytest

from vslam_weather_ros.export import export, ned_to_map, open_source
from vslam_weather_ros.formats.native import open_sequence, read_png_rgb
from vslam_weather_ros.formats.tum import read_tum
from vslam_weather_ros.frames import base_to_optical
import yaml


@pytest.fixture(scope='module')
def native(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_native_sequence(tmp_path_factory.mktemp('te') / 'terrain_fog_25', frames=4,
                                width=160, height=120, sequence_id='terrain_fog_25')


def test_tum_base_is_map_flu_with_exact_stamps(native: Path, tmp_path: Path) -> None:
    out = tmp_path / 'gt.tum.txt'
    assert export(open_source(native), 'tum', out).frames == 4
    lines = out.read_text().splitlines()
    assert lines[0] == '# timestamp tx ty tz qx qy qz qw'
    first = lines[1].split()
    seq = open_sequence(native)
    sec, nsec = divmod(seq.records[0].stamp_ns, 10**9)
    assert first[0] == f'{sec}.{nsec:09d}' and len(first) == 8
    for rec, (stamp, pose) in zip(seq.records, read_tum(out)):
        expected = ned_to_map(rec.T_ned_body)
        assert stamp == rec.stamp_ns
        assert np.array_equal(pose.position, expected.position)
        assert np.array_equal(pose.quat_wxyz, expected.quat_wxyz)


def test_tum_left_optical(native: Path, tmp_path: Path) -> None:
    out = tmp_path / 'cam.tum.txt'
    export(open_source(native), 'tum', out, tum_pose='left_optical')
    seq = open_sequence(native)
    mount = base_to_optical(seq.rig.mount_ned('left'))
    for rec, (_, pose) in zip(seq.records, read_tum(out)):
        expected = ned_to_map(rec.T_ned_body).compose(mount)
        assert np.allclose(pose.matrix(), expected.matrix(), atol=1e-12)
    # optical z (forward) is map x at the start: the car starts facing +x
    _, first = next(read_tum(out))
    assert np.allclose(first.rotation[:, 2], [1, 0, 0], atol=1e-9)


def test_euroc_layout_images_and_sensor_yaml(native: Path, tmp_path: Path) -> None:
    out = tmp_path / 'eu'
    assert export(open_source(native), 'euroc', out).frames == 4
    seq = open_sequence(native)
    stamps = [r.stamp_ns for r in seq.records]
    assert [int(x) for x in (out / 'timestamps.txt').read_text().split()] == stamps
    for cam, idx in (('cam0', 0), ('cam1', 1)):
        with open(out / 'mav0' / cam / 'data.csv') as f:
            rows = list(csv.reader(f))
        assert rows[0][0].startswith('#timestamp')
        assert [int(r[0]) for r in rows[1:]] == stamps
        for rec, row in zip(seq.records, rows[1:]):
            img = read_png_rgb(out / 'mav0' / cam / 'data' / row[1])
            assert np.array_equal(img, seq.read_images(rec.index)[idx])
        sensor = yaml.safe_load((out / 'mav0' / cam / 'sensor.yaml').read_text())
        assert sensor['intrinsics'] == [80.0, 80.0, 80.0, 60.0]
        assert sensor['resolution'] == [160, 120]
        T_bs = np.array(sensor['T_BS']['data']).reshape(4, 4)  # noqa: N806
        assert T_bs[1, 3] == pytest.approx(0.26 if cam == 'cam0' else -0.26)  # FLU: left = +y
        assert T_bs[2, 3] == pytest.approx(1.9)
    with open(out / 'mav0' / 'state_groundtruth_estimate0' / 'data.csv') as f:
        gt = list(csv.reader(f))
    assert len(gt) == 5 and len(gt[1]) == 17


def test_orbslam3_settings_parse_with_opencv(native: Path, tmp_path: Path) -> None:
    out = tmp_path / 'eu'
    export(open_source(native), 'euroc', out)
    fs = cv2.FileStorage(str(out / 'orbslam3_stereo.yaml'), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    assert fs.getNode('File.version').string() == '1.0'
    assert fs.getNode('Camera.type').string() == 'PinHole'
    assert fs.getNode('Camera1.fx').real() == 80.0 and fs.getNode('Camera2.cy').real() == 60.0
    # ORB-SLAM3's Settings reads these with readParameter<int> / <float>: types matter
    assert fs.getNode('Camera.width').isInt() and int(fs.getNode('Camera.width').real()) == 160
    assert fs.getNode('Camera.height').isInt()
    assert fs.getNode('Camera1.k1').isReal() and fs.getNode('Stereo.ThDepth').isReal()
    t_c1_c2 = fs.getNode('Stereo.T_c1_c2').mat()
    assert t_c1_c2.shape == (4, 4) and t_c1_c2[0, 3] == pytest.approx(0.52)
    assert np.allclose(t_c1_c2[:3, :3], np.eye(3))
    # The grey image ORB-SLAM3 tracks on: stereo_euroc loads with cv::imread (BGR), Tracking
    # converts with RGB2GRAY if Camera.RGB else BGR2GRAY; it must be the source's true grey.
    is_rgb = int(fs.getNode('Camera.RGB').real())
    fs.release()
    loaded = cv2.imread(str(sorted((out / 'mav0' / 'cam0' / 'data').glob('*.png'))[0]),
                        cv2.IMREAD_UNCHANGED)
    gray = cv2.cvtColor(loaded, cv2.COLOR_RGB2GRAY if is_rgb else cv2.COLOR_BGR2GRAY)
    left, _ = open_sequence(native).read_images(0)
    assert np.array_equal(gray, cv2.cvtColor(left, cv2.COLOR_RGB2GRAY))


def test_euroc_from_bag_encodes_same_pixels(native: Path, tmp_path: Path) -> None:
    export(open_source(native), 'mcap', tmp_path / 'b_bag')
    export(open_source(tmp_path / 'b_bag'), 'euroc', tmp_path / 'eu')
    seq = open_sequence(native)
    rec = seq.records[2]
    img = read_png_rgb(tmp_path / 'eu' / 'mav0' / 'cam1' / 'data' / f'{rec.stamp_ns}.png')
    assert np.array_equal(img, seq.read_images(2)[1])


def test_orbslam3_settings_switch_loop_closing_off_only_when_asked(tmp_path: Path) -> None:
    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.formats.euroc import orbslam3_settings

    rig = StereoRig.paper(160, 120)
    for loop_closing in (True, False):
        path = tmp_path / f'lc{int(loop_closing)}.yaml'
        path.write_text(orbslam3_settings(rig, 30.0, loop_closing=loop_closing))
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        node = fs.getNode('loopClosing')
        if loop_closing:
            assert node.empty()                    # ORB-SLAM3's default: on
        else:
            assert node.isInt() and int(node.real()) == 0
        fs.release()
