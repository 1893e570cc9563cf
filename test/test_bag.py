"""rosbag2 MCAP written by rosbags, checked by independent readers (mcap, mcap_ros2, PyYAML)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
from test.helpers import make_native_sequence

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest

from vslam_weather_ros.errors import RecorderError, SequenceError
from vslam_weather_ros.export import export, open_source
from vslam_weather_ros.formats import bag as bagfmt
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.topics import TOPICS
import yaml

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp('bag')
    seq = make_native_sequence(tmp / 'urban_default', frames=4, width=160, height=120)
    bag = tmp / 'urban_default_bag'
    export(open_source(seq), 'mcap', bag)
    return seq, bag


def _mcap_file(bag: Path) -> Path:
    files = list(bag.glob('*.mcap'))
    assert len(files) == 1, files
    return files[0]


def test_metadata_yaml_is_rosbag2_v9_with_counts_and_qos(exported: tuple[Path, Path]) -> None:
    _, bag = exported
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == [_mcap_file(bag).name]
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts[TOPICS.left_image] == counts[TOPICS.right_image] == counts[TOPICS.odom] == 4
    assert counts[TOPICS.tf_static] == 1
    assert info['message_count'] == sum(counts.values())
    # mcap's own count agrees with metadata.yaml
    with open(_mcap_file(bag), 'rb') as stream:
        n = sum(1 for _ in make_reader(stream).iter_messages())
    assert n == info['message_count']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles'][0]
           for t in info['topics_with_message_count']}
    assert qos[TOPICS.left_image]['reliability'] == 'reliable'
    assert qos[TOPICS.left_image]['depth'] == 10
    assert qos[TOPICS.tf_static]['durability'] == 'transient_local'


def test_mcap_reader_validates_crcs_and_sees_ros2_profile(exported: tuple[Path, Path]) -> None:
    _, bag = exported
    records = list(StreamReader(str(_mcap_file(bag)), validate_crcs=True).records)
    header = records[0]
    assert header.profile == 'ros2'
    schemas = {r.name: r for r in records if type(r).__name__ == 'Schema'}
    assert schemas[bagfmt.IMAGE].encoding == 'ros2msg'
    # schema carries its dependencies (std_msgs/Header, builtin_interfaces/Time)
    assert 'MSG: std_msgs/Header' in schemas[bagfmt.IMAGE].data.decode()
    channels = [r for r in records if type(r).__name__ == 'Channel']
    assert {c.message_encoding for c in channels} == {'cdr'}
    left = next(c for c in channels if c.topic == TOPICS.left_image)
    assert 'reliability: reliable' in left.metadata['offered_qos_profiles']


def test_mcap_ros2_decodes_image_equal_to_source(exported: tuple[Path, Path]) -> None:
    seq_path, bag = exported
    seq = open_sequence(seq_path)
    with open(_mcap_file(bag), 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(m.log_time, msg) for _, _, m, msg in
                   reader.iter_decoded_messages(topics=[TOPICS.left_image])]
    assert [t for t, _ in decoded] == [r.stamp_ns for r in seq.records]
    stamp_ns, img = decoded[1]
    assert img.encoding == 'rgb8' and (img.width, img.height) == (160, 120)
    assert img.header.stamp.sec * 10**9 + img.header.stamp.nanosec == stamp_ns
    assert img.header.frame_id == 'left_camera_optical_frame'
    pixels = np.frombuffer(bytes(img.data), np.uint8).reshape(120, 160, 3)
    assert np.array_equal(pixels, seq.read_images(1)[0])


def test_rosbags_reader_and_camera_info_numbers(exported: tuple[Path, Path]) -> None:
    _, bag = exported
    with bagfmt.open_bag(bag) as reader:
        topics = reader.topics
        assert topics[TOPICS.right_info].msgtype == bagfmt.CAMERA_INFO
        assert topics[TOPICS.clock].qos[0].reliability == 'reliable'
        infos = [bagfmt.deserialize(m.data, m.msgtype)
                 for m in reader.messages([TOPICS.right_info])]
    assert len(infos) == 4
    right = infos[0]
    assert right.k.tolist() == [80.0, 0.0, 80.0, 0.0, 80.0, 60.0, 0.0, 0.0, 1.0]
    assert right.p[3] == pytest.approx(-80.0 * 0.52)
    assert right.distortion_model == 'plumb_bob' and not right.d.any()


def test_zstd_chunks_read_by_mcap_and_rosbags(exported: tuple[Path, Path],
                                              tmp_path: Path) -> None:
    seq_path, _ = exported
    bag = tmp_path / 'z_bag'
    export(open_source(seq_path), 'mcap', bag, bag_options=bagfmt.BagOptions(compression='zstd'))
    chunks = [r for r in StreamReader(str(_mcap_file(bag)), validate_crcs=True,
                                      emit_chunks=True).records
              if type(r).__name__ == 'Chunk']
    assert chunks and {c.compression for c in chunks} == {'zstd'}
    with bagfmt.open_bag(bag) as reader:
        assert reader.topics[TOPICS.left_image].count == 4


_CRASH_SCRIPT = """
import os, signal, sys
from vslam_weather_ros.formats import bag as bagfmt
w = bagfmt.BagWriter(sys.argv[1], options=bagfmt.BagOptions(chunk_size_bytes=64 * 1024,
                                                           flush_interval_s=0))
w.open()
w.add_topic('/blob', 'std_msgs/msg/String')
for i in range(40):
    data = bagfmt.serialize(bagfmt.typestore().types['std_msgs/msg/String'](
        data=str(i) * 20000), 'std_msgs/msg/String')
    w.write('/blob', 1000 + i, data)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_leaves_complete_chunks_readable(tmp_path: Path) -> None:
    bag = tmp_path / 'killed'
    proc = subprocess.run([sys.executable, '-c', _CRASH_SCRIPT, str(bag)], cwd=ROOT,
                          capture_output=True, timeout=60)
    assert proc.returncode == -9, proc.stderr.decode()
    assert not (bag / 'metadata.yaml').exists()
    seen = []
    with pytest.raises(Exception):  # the tail (pending chunk, no footer) is cut off
        for record in StreamReader(str(bag / 'killed.mcap'), validate_crcs=True).records:
            if type(record).__name__ == 'Message':
                seen.append(record.log_time)
    # 40 messages of ~20-40 kB in 64 kB chunks: all but the last pending chunk are on disk
    size = (bag / 'killed.mcap').stat().st_size
    assert len(seen) >= 30, f'{len(seen)} of 40 messages readable in {size} bytes'
    assert seen == list(range(1000, 1000 + len(seen))), seen
    with pytest.raises(SequenceError, match='no metadata.yaml'):
        bagfmt.open_bag(bag)


def test_writer_refuses_existing_path(tmp_path: Path) -> None:
    (tmp_path / 'taken').mkdir()
    with pytest.raises(RecorderError, match='exists already'):
        bagfmt.BagWriter(tmp_path / 'taken').open()


def test_writer_unwritable_parent(tmp_path: Path) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    with pytest.raises(RecorderError, match='is not a directory'):
        bagfmt.BagWriter(blocker / 'bag').open()


def test_unknown_type_is_one_clear_line(tmp_path: Path) -> None:
    with bagfmt.BagWriter(tmp_path / 'b') as writer:
        with pytest.raises(RecorderError, match="/x: message type 'foo_msgs/msg/Bar' is unknown"):
            writer.add_topic('/x', 'foo_msgs/msg/Bar')


@pytest.mark.parametrize('content', [b'', b'\x89MCAP0\r\n garbage that is not a record'])
def test_malformed_mcap_is_one_line(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / 'bad.mcap'
    path.write_bytes(content)
    with pytest.raises(SequenceError, match=r'bag .*bad\.mcap is malformed') as info:
        bagfmt.open_bag(path)
    assert '\n' not in str(info.value)


def test_malformed_metadata_is_one_line(tmp_path: Path) -> None:
    bag = tmp_path / 'b'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: [}')
    with pytest.raises(SequenceError, match='is malformed') as info:
        bagfmt.open_bag(bag)
    assert '\n' not in str(info.value)


def test_header_stamp_without_decoding(exported: tuple[Path, Path]) -> None:
    _, bag = exported
    with bagfmt.open_bag(bag) as reader:
        for m in reader.messages([TOPICS.odom, TOPICS.left_info]):
            assert bagfmt.header_stamp_ns(m.data) == m.log_time_ns


def test_split_bag_is_one_rosbag2_with_several_files(tmp_path: Path) -> None:
    bag = tmp_path / 'split'
    string = bagfmt.typestore().types['std_msgs/msg/String']
    with bagfmt.SplitBagWriter(bag, max_bytes=200_000, custom_data={'k': 'v'}) as writer:
        writer.add_topic('/s', 'std_msgs/msg/String')
        for i in range(50):
            writer.write('/s', 1000 + i, bagfmt.serialize(string(data=f'{i:04d}' * 5000),
                                                          'std_msgs/msg/String'))
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert len(files) >= 4 and files[0] == 'split_0.mcap'
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'split_{i}.mcap' for i in range(len(files))]
    assert info['message_count'] == 50
    assert info['topics_with_message_count'][0]['message_count'] == 50
    per_file = []
    for name in info['relative_file_paths']:
        with open(bag / name, 'rb') as stream:
            per_file.append(sum(1 for _ in make_reader(stream).iter_messages()))
    assert per_file == [f['message_count'] for f in info['files']] and sum(per_file) == 50
    with bagfmt.open_bag(bag) as reader:
        got = [(m.log_time_ns, bagfmt.deserialize(m.data, m.msgtype).data[:4])
               for m in reader.messages()]
        assert reader.custom_data == {'k': 'v'}
    assert got == [(1000 + i, f'{i:04d}') for i in range(50)]


def test_bag_frame_source_serves_recorded_bytes(exported: tuple[Path, Path],
                                                tmp_path: Path) -> None:
    from vslam_weather_ros.paths import locate
    from vslam_weather_ros.playback.source import open_source as open_playback

    seq_path, bag = exported
    located = locate('urban_default', bag.parent)  # native folder wins over <id>_bag
    assert located is not None and located.kind == 'native'
    only_bag = tmp_path / 'root'
    only_bag.mkdir()
    export(open_source(seq_path), 'mcap', only_bag / 'urban_default_bag',
           qos_reliability='best_effort')
    located = locate('urban_default', only_bag)
    assert located is not None and located.kind == 'bag'
    for path in (located.path, located.path / 'urban_default_bag.mcap'):
        source = open_playback(path, located.kind)
        try:
            assert list(source.stamps_ns) == [r.stamp_ns for r in open_sequence(seq_path).records]
            topics = {ch.topic: ch for ch in source.channels}
            assert TOPICS.clock not in topics  # the player publishes its own with --clock
            assert topics[TOPICS.left_image].reliability == 'best_effort'  # recorded QoS
            assert (source.rig.width, source.rig.height) == (160, 120)
            with bagfmt.open_bag(path) as reader:
                want = [m.data for m in reader.messages([TOPICS.right_image])]
            right = source.channels.index(topics[TOPICS.right_image])
            got = [data for i in range(len(source.stamps_ns))
                   for ch, data in source.load(i).items if ch == right]
            assert got == want
            frame0 = source.load(0)
            assert len(frame0.items) == len(source.channels)  # every topic once per frame
        finally:
            source.close()
