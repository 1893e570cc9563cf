"""native <-> MCAP round trips and the export CLI (bad input: one line, exit 1 / 2)."""

from __future__ import annotations

from pathlib import Path
from test.helpers import make_native_sequence

import numpy as np
import pytest

from vslam_weather_ros.cli.export import main
from vslam_weather_ros.errors import ExportError, SequenceError
from vslam_weather_ros.export import export, open_source
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.topics import TOPICS
import yaml


@pytest.fixture(scope='module')
def native(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_native_sequence(tmp_path_factory.mktemp('exp') / 'urban_fog_50', frames=5,
                                width=160, height=120, sequence_id='urban_fog_50')


def _assert_identical(a_path: Path, b_path: Path) -> None:
    a, b = open_sequence(a_path), open_sequence(b_path)
    assert len(a) == len(b) > 0
    for ra, rb in zip(a.records, b.records):
        assert ra.stamp_ns == rb.stamp_ns
        assert np.array_equal(ra.T_ned_body.position, rb.T_ned_body.position)
        assert np.array_equal(ra.T_ned_body.quat_wxyz, rb.T_ned_body.quat_wxyz)
        for x, y in zip(a.read_images(ra.index), b.read_images(rb.index)):
            assert np.array_equal(x, y)


def test_native_mcap_native_is_pixel_and_pose_identical(native: Path, tmp_path: Path) -> None:
    bag = tmp_path / 'b_bag'
    result = export(open_source(native), 'mcap', bag)
    assert result.frames == 5 and result.messages == 5 * 7 + 1  # clock, 2+2, odom, tf; static
    back = tmp_path / 'back'
    assert export(open_source(bag), 'native', back).frames == 5
    _assert_identical(native, back)
    meta = open_sequence(back).meta
    assert meta.sequence_id == 'urban_fog_50' and (meta.rig.width, meta.rig.height) == (160, 120)
    # Once through the reader (which renormalises quaternions) the files are a fixed point:
    # a second round trip reproduces them byte for byte.
    export(open_source(back), 'mcap', tmp_path / 'c_bag')
    export(open_source(tmp_path / 'c_bag'), 'native', tmp_path / 'again')
    for name in ('airsim_rec.txt', 'camera_info.csv'):
        assert (back / name).read_bytes() == (tmp_path / 'again' / name).read_bytes()


def test_bare_mcap_file_is_an_input(native: Path, tmp_path: Path) -> None:
    bag = tmp_path / 'b_bag'
    export(open_source(native), 'mcap', bag)
    back = tmp_path / 'back'
    export(open_source(bag / 'b_bag.mcap'), 'native', back)
    _assert_identical(native, back)


def test_stamps_and_odometry_match_player_convention(native: Path, tmp_path: Path) -> None:
    bag = tmp_path / 'b_bag'
    export(open_source(native), 'mcap', bag)
    seq = open_sequence(native)
    with bagfmt.open_bag(bag) as reader:
        odoms = [(m.log_time_ns, bagfmt.deserialize(m.data, m.msgtype))
                 for m in reader.messages([TOPICS.odom])]
        tfs = [(m.log_time_ns, bagfmt.deserialize(m.data, m.msgtype))
               for m in reader.messages([TOPICS.tf])]
        assert reader.topics[TOPICS.tf].qos[0].depth == 100  # as tf2's broadcaster
    assert len(odoms) == len(tfs) == len(seq.records)
    for rec, (log_ns, odom), (tf_log_ns, tf) in zip(seq.records, odoms, tfs):
        assert log_ns == tf_log_ns == rec.stamp_ns
        assert odom.header.frame_id == 'map' and odom.child_frame_id == 'base_link'
        p = odom.pose.pose.position
        ned = rec.T_ned_body.position
        assert (p.x, p.y, p.z) == (ned[0], -ned[1], -ned[2])  # NED -> FLU
        (transform,) = tf.transforms  # /tf: the same pose, frames and stamp
        assert (transform.header.frame_id, transform.child_frame_id) == ('map', 'base_link')
        assert transform.header.stamp == odom.header.stamp
        t, q, o = transform.transform.translation, transform.transform.rotation, \
            odom.pose.pose.orientation
        assert (t.x, t.y, t.z) == (p.x, p.y, p.z)
        assert (q.w, q.x, q.y, q.z) == (o.w, o.x, o.y, o.z)


def test_refuses_existing_output(native: Path, tmp_path: Path) -> None:
    (tmp_path / 'taken').mkdir()
    with pytest.raises(ExportError, match='exists already'):
        export(open_source(native), 'mcap', tmp_path / 'taken')
    assert not any(p.name.startswith('.taken') for p in tmp_path.iterdir())


def test_bag_without_images_is_one_line(tmp_path: Path) -> None:
    with bagfmt.BagWriter(tmp_path / 'odd') as writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
    with pytest.raises(SequenceError, match='has no /stereo/left/image_raw topic'):
        open_source(tmp_path / 'odd')


def test_cli_seq_from_data_root_and_ros_args(native: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    argv = ['--seq', 'urban_fog_50', '--data-root', str(native.parent), '--to', 'mcap',
            '--out', str(tmp_path), '--no-progress', '--ros-args', '-r', '__node:=x']
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert 'urban_fog_50_bag' in out and '5 frames' in out
    info = yaml.safe_load((tmp_path / 'urban_fog_50_bag' / 'metadata.yaml').read_text())
    # 5 x (clock, 2 images, 2 infos, odometry, /tf) + /tf_static
    assert info['rosbag2_bagfile_information']['message_count'] == 36
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith('export: error:') and 'exists already' in err and '\n' not in err


def test_cli_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['--path', str(tmp_path / 'nope'), '--to', 'tum']) == 1
    assert 'no such file or folder' in capsys.readouterr().err
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'not an mcap')
    assert main(['--path', str(bad), '--to', 'native']) == 1
    assert 'is malformed' in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(['--path', str(bad), '--to', 'rosbag1'])
    assert info.value.code == 2
