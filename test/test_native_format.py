"""Native folder format: bit-exact round trip, AirSim-style tolerance, one-line errors."""

from __future__ import annotations

from pathlib import Path
from test.helpers import make_native_sequence, textured_image

import numpy as np
import pytest
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.formats import native
from vslam_weather_ros.formats.native import open_sequence, SequenceMeta, SequenceWriter
from vslam_weather_ros.frames import body_to_camera, Pose


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=4, write_depth=True)
    seq = open_sequence(path)
    assert len(seq) == 4
    assert seq.rig == StereoRig.paper(64, 48)
    assert seq.meta is not None and seq.meta.sequence_id == 'test_seq'
    for i, frame in enumerate(seq):
        np.testing.assert_array_equal(frame.left, textured_image(48, 64, 2 * i))
        np.testing.assert_array_equal(frame.right, textured_image(48, 64, 2 * i + 1))
        assert frame.record.left_path.name == f'fron_left_{frame.stamp_ns}.png'
        yaw = 0.1 * i
        expect = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        np.testing.assert_array_equal(frame.record.T_ned_body.position,
                                      [0.5 * i, 0.01 * i, -0.02 * i])
        np.testing.assert_allclose(frame.record.T_ned_body.quat_wxyz, expect, atol=1e-15)
        cam = body_to_camera(frame.record.T_ned_body, seq.rig.mount_ned('left'))
        np.testing.assert_allclose(frame.record.T_ned_camera.position, cam.position, atol=1e-12)
    depth = seq.read_depth(2)
    assert depth is not None
    np.testing.assert_array_equal(depth[0], np.full((48, 64), 7.0, np.float32))
    stamps = seq.stamps_ns
    assert stamps[0] == 1_700_000_000_000_000_000 and np.all(np.diff(stamps) > 0)


def test_layout_matches_the_dataset(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2)
    assert sorted(p.name for p in path.iterdir()) == [
        'airsim_rec.txt', 'camera_info.csv', 'images', 'sequence.yaml']
    header = (path / 'airsim_rec.txt').read_text().splitlines()[0].split('\t')
    assert header == list(native.REC_COLUMNS)
    assert (path / 'camera_info.csv').read_text().splitlines()[0] == ','.join(
        native.CAMERA_COLUMNS)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')], 'temp folder left'


def test_writer_refuses_to_overwrite_and_keeps_old_data(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2)
    before = (path / 'airsim_rec.txt').read_bytes()
    with pytest.raises(SequenceError, match='already exists; refusing to overwrite'):
        make_native_sequence(path, frames=3)
    assert (path / 'airsim_rec.txt').read_bytes() == before


def test_overwrite_replaces_only_when_complete(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2)
    meta = SequenceMeta(rig=StereoRig.paper(64, 48))
    with pytest.raises(RuntimeError):
        with SequenceWriter(path, meta=meta, overwrite=True) as writer:
            writer.write(1, textured_image(48, 64, 0), textured_image(48, 64, 1),
                         Pose.identity())
            raise RuntimeError('killed mid-write')
    assert len(open_sequence(path)) == 2, 'aborted overwrite must leave the old sequence'
    assert [p.name for p in tmp_path.iterdir()] == ['seq']


def test_in_place_writer_is_consistent_up_to_its_last_line(tmp_path: Path) -> None:
    meta = SequenceMeta(rig=StereoRig.paper(64, 48))
    writer = SequenceWriter(tmp_path / 'live', meta=meta, atomic=False, workers=1)
    for i in range(6):
        writer.write(1000 + i, textured_image(48, 64, i), textured_image(48, 64, i + 9),
                     Pose.identity())
    writer._flush_done(block=True)
    # Simulated kill: no close(), no sequence.yaml; what has lines must read back.
    seq = open_sequence(tmp_path / 'live')
    assert 1 <= len(seq) <= 6
    assert seq.rig == meta.rig, 'sequence.yaml is written at the start, not only on close'
    np.testing.assert_array_equal(seq[0].left, textured_image(48, 64, 0))
    writer.abort()


def _airsim_folder(root: Path, *, lines: list[str], camera_lines: list[str] | None = None,
                   images: list[str] = (), eol: str = '\r\n') -> Path:
    root.mkdir()
    (root / 'images').mkdir()
    img = textured_image(48, 64, 5)
    for name in images:
        (root / 'images' / name).write_bytes(native.encode_png_rgb(img))
    (root / 'airsim_rec.txt').write_text(eol.join(lines) + eol, newline='')
    if camera_lines is not None:
        (root / 'camera_info.csv').write_text(eol.join(camera_lines) + eol, newline='')
    return root


def test_reads_airsim_style_files(tmp_path: Path) -> None:
    stamps = [1589212345678, 1589212345711, 1589212345745]  # AirSim recorder: milliseconds
    names = [(f'img_fron_left_{s}.png', f'img_fron_right_{s}.png') for s in stamps]
    lines = ['VehicleName\tTimeStamp\tPOS_X\tPOS_Y\tPOS_Z\tQ_W\tQ_X\tQ_Y\tQ_Z\tImageFile']
    for s, (left, right) in zip(stamps, names):
        lines.append(f'PhysXCar\t{s}\t1.0\t2.0\t-0.5\t1\t0\t0\t0\t{right};{left}')
    # camera_info.csv: other column order, lower case, extra column, comma separated.
    cam = ['q_w,q_x,q_y,q_z,timestamp,pos_x,pos_y,pos_z,extra']
    for s in stamps:
        cam.append(f'1,0,0,0,{s},1.0,1.74,-2.4,junk')
    root = _airsim_folder(tmp_path / 'airsim', lines=lines, camera_lines=cam,
                          images=[n for pair in names for n in pair])
    seq = open_sequence(root)
    assert len(seq) == 3
    assert seq.records[1].stamp_ns == 1589212345711 * 1_000_000
    assert seq.records[0].left_path.name == names[0][0], 'left/right told apart by name'
    np.testing.assert_allclose(seq.records[0].T_ned_camera.position, [1.0, 1.74, -2.4])
    np.testing.assert_allclose(seq.records[0].T_ned_body.position, [1.0, 2.0, -0.5])
    assert seq.read_images(2)[0].shape == (48, 64, 3)


def test_ground_truth_from_rec_when_csv_absent(tmp_path: Path) -> None:
    lines = ['TimeStamp,ImageFile,POS_X,POS_Y,POS_Z,Q_W,Q_X,Q_Y,Q_Z',
             '100,left_a.png;right_a.png,3,0,0,1,0,0,0']
    root = _airsim_folder(tmp_path / 's', lines=lines, images=['left_a.png', 'right_a.png'],
                          eol='\n')
    rec = open_sequence(root).records[0]
    np.testing.assert_allclose(rec.T_ned_camera.position, [3.0, -0.26, -1.9])


@pytest.mark.parametrize('mutate, message', [
    (lambda t: t.replace('\t1700000000033333334\t', '\t1700000000000000000\t'),
     r'airsim_rec.txt:3: duplicate timestamp'),
    (lambda t: t.replace('\t1700000000033333334\t', '\t1600000000000000000\t'),
     r'airsim_rec.txt:3: timestamp 1600000000000000000 goes back'),
    (lambda t: t.replace('\t0.5\t', '\tnan\t', 1), r'airsim_rec.txt:3: pose has NaN'),
    (lambda t: t.replace('\t0.5\t', '\tabc\t', 1), r'airsim_rec.txt:3: pose is not numeric'),
    (lambda t: t + 'PhysXCar\t17\n', r'airsim_rec.txt:5: malformed line: 2 fields'),
    (lambda t: t.replace('TimeStamp', 'Time'), r'header lacks column\(s\) TimeStamp'),
])
def test_validation_names_file_and_line(tmp_path: Path, mutate, message: str) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=3)
    rec = path / 'airsim_rec.txt'
    rec.write_text(mutate(rec.read_text()))
    with pytest.raises(SequenceError, match=message):
        open_sequence(path)


def test_missing_image_and_missing_pose(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=3)
    victim = sorted((path / 'images').iterdir())[1]
    victim.unlink()
    missing = rf'airsim_rec.txt:\d: image .*{victim.name} is missing'
    with pytest.raises(SequenceError, match=missing):
        open_sequence(path)
    open_sequence(path, check_images=False)
    cam = path / 'camera_info.csv'
    cam.write_text('\n'.join(cam.read_text().splitlines()[:-1]) + '\n')
    with pytest.raises(SequenceError, match=r'camera_info.csv: no pose for timestamp'):
        open_sequence(path, check_images=False)


def test_not_a_sequence(tmp_path: Path) -> None:
    with pytest.raises(SequenceError, match='no such sequence folder'):
        open_sequence(tmp_path / 'nope')
    with pytest.raises(SequenceError, match='not a native sequence'):
        open_sequence(tmp_path)


@pytest.mark.parametrize('stamps, factor', [
    ([0, 33, 66], 1_000_000), ([1589212345678], 1_000_000), ([0, 33_333, 66_667], 1_000),
    ([0, 33_333_333], 1), ([1_700_000_000_000_000_000], 1)])
def test_stamp_unit_detection(stamps: list[int], factor: int) -> None:
    assert native.stamp_unit_factor(stamps) == factor


def test_depth_png_encoding_keeps_sky_and_far() -> None:
    depth = np.array([[np.inf, 1.2345, 70.0]], np.float32)
    back = native.depth_from_png_mm(native.depth_to_png_mm(depth))
    assert np.isinf(back[0, 0]) and back[0, 1] == pytest.approx(1.234, abs=1e-3)
    assert back[0, 2] == pytest.approx(65.535)


def test_folder_without_yaml_gets_the_paper_rig_at_its_image_size(tmp_path: Path) -> None:
    path = make_native_sequence(tmp_path / 'seq', frames=2, width=160, height=120)
    (path / 'sequence.yaml').unlink()
    seq = open_sequence(path)
    assert seq.meta is None
    assert (seq.rig.width, seq.rig.height, seq.rig.fx, seq.rig.cx) == (160, 120, 80.0, 80.0)


def test_writer_normalises_quaternions_so_camera_poses_round_trip(tmp_path: Path) -> None:
    meta = SequenceMeta(rig=StereoRig.paper(64, 48))
    q = np.array([0.9, 0.0, 0.0, 0.3])  # not unit: 0.948...
    unit = q / np.linalg.norm(q)
    outputs = []
    for name, quat in (('raw', q), ('unit', unit)):
        with SequenceWriter(tmp_path / name, meta=meta) as writer:
            writer.write(1, textured_image(48, 64, 0), textured_image(48, 64, 1),
                         Pose(np.array([1.0, 2.0, 3.0]), quat))
        outputs.append((tmp_path / name / 'camera_info.csv').read_text())
    assert outputs[0] == outputs[1]
