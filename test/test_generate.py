"""Offline generation: real MuJoCo frames into the native format, read back by the reader."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
from test.helpers import differing_files, installed_executable, sequence_files
import time

import numpy as np
import pytest
from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import expand_ids, parse_sequence_id
from vslam_weather_ros.cli import generate as cli
from vslam_weather_ros.errors import ParameterError, SequenceError
from vslam_weather_ros.formats.native import open_sequence
from vslam_weather_ros.generate import (generate_sequence, GenerationOptions, parse_shard,
                                        shard_specs)
from vslam_weather_ros.sim.simulator import drive_route, Simulator
import yaml

pytestmark = pytest.mark.render

SMALL = GenerationOptions(rig=StereoRig.paper(160, 120), max_frames=4)


@pytest.fixture(scope='module')
def urban(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('gen')
    result = generate_sequence(parse_sequence_id('urban_default'), out,
                               GenerationOptions(rig=StereoRig.paper(160, 120), max_frames=4,
                                                 write_depth=True), progress=False)
    assert result.frames == 4 and not result.route_completed
    return result.path


def test_output_reads_back_with_the_ground_truth_of_the_drive(urban: Path) -> None:
    seq = open_sequence(urban)
    assert len(seq) == 4
    assert seq.meta.world == 'urban' and seq.meta.rig == StereoRig.paper(160, 120)
    truth = drive_route(SMALL.sim_config(parse_sequence_id('urban_default')))
    np.testing.assert_array_equal(seq.stamps_ns, truth.stamps_ns)
    for i, rec in enumerate(seq.records):
        np.testing.assert_allclose(rec.T_ned_body.position, truth.positions_ned[i], atol=1e-9)
        np.testing.assert_allclose(rec.T_ned_body.quat_wxyz, truth.quats_wxyz[i], atol=1e-9)
    left, right = seq.read_images(3)
    assert left.shape == (120, 160, 3) and left.dtype == np.uint8
    assert left.std() > 20 and not np.array_equal(left, right)  # a scene, two viewpoints
    depth_left, _ = seq.read_depth(3)
    finite = np.isfinite(depth_left) & (depth_left > 0)
    assert 0.2 < finite.mean() < 1.0  # ground and houses near, sky far
    meta = yaml.safe_load((urban / 'sequence.yaml').read_text())
    assert meta['seed'] == 0 and meta['rate_hz'] == 30.0 and meta['software']['version']
    assert meta['software']['png_deflate'].startswith(('libdeflate', 'zlib'))  # provenance
    host = meta['software']['render_host']  # where it was rendered: llvmpipe's bits vary
    assert host['gl_renderer'] and not host['gl_renderer'].startswith('unknown'), host
    assert host['cpu_flags'] and seq.meta.render_host == host
    assert meta['extra']['route']['world'] == 'urban'
    assert len(meta['extra']['route']['steps']) == 10 and meta['extra']['route']['frames'] == 4
    assert meta['depth']['present'] is True
    assert not list(urban.parent.glob('.*partial*'))


def test_same_id_and_seed_give_identical_bytes(urban: Path, tmp_path: Path) -> None:
    again = generate_sequence(parse_sequence_id('urban_default'), tmp_path,
                              GenerationOptions(rig=StereoRig.paper(160, 120), max_frames=4,
                                                write_depth=True), progress=False)
    assert not differing_files(again.path, urban)


def test_weather_sequences_are_deterministic_too(tmp_path: Path) -> None:
    spec = parse_sequence_id('urban_rain_50')  # particles + road wetness + haze
    options = GenerationOptions(rig=StereoRig.paper(160, 120), max_frames=3)
    a = generate_sequence(spec, tmp_path / 'a', options, progress=False)
    b = generate_sequence(spec, tmp_path / 'b', options, progress=False)
    assert not differing_files(a.path, b.path)


def test_weather_changes_pixels_only(urban: Path, tmp_path: Path) -> None:
    fog = generate_sequence(parse_sequence_id('urban_fog_75'), tmp_path, SMALL, progress=False)
    assert (fog.path / 'airsim_rec.txt').read_bytes() == (urban / 'airsim_rec.txt').read_bytes()
    assert (fog.path / 'camera_info.csv').read_bytes() == (
        urban / 'camera_info.csv').read_bytes()
    name = sorted((urban / 'images').iterdir())[-1].name
    assert (fog.path / 'images' / name).read_bytes() != (urban / 'images' / name).read_bytes()


def test_existing_output_is_refused_and_left_untouched(urban: Path) -> None:
    before = sequence_files(urban)
    with pytest.raises(SequenceError, match='already exists'):
        generate_sequence(parse_sequence_id('urban_default'), urban.parent, SMALL,
                          progress=False)
    skipped = generate_sequence(parse_sequence_id('urban_default'), urban.parent,
                                GenerationOptions(skip_existing=True), progress=False)
    assert skipped.skipped and sequence_files(urban) == before


class _InterruptedSimulator(Simulator):
    """The real simulator, with a Ctrl-C arriving after the third frame."""

    def frames(self):  # noqa: ANN201
        for frame in super().frames():
            if frame.index == 3:
                raise KeyboardInterrupt
            yield frame


def test_interrupt_leaves_no_sequence_under_the_final_name(tmp_path: Path) -> None:
    spec = parse_sequence_id('terrain_default')
    with pytest.raises(KeyboardInterrupt):
        generate_sequence(spec, tmp_path, GenerationOptions(rig=StereoRig.paper(160, 120),
                                                            max_frames=10),
                          progress=False, sim_factory=_InterruptedSimulator)
    assert list(tmp_path.iterdir()) == []  # neither terrain_default nor a .partial folder


def test_dry_run_lists_this_shards_ids(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    assert cli.main(['--seq', 'all', '--shard', '1/4', '--dry-run', '--out', str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    expected = [s.id for s in shard_specs(expand_ids('all'), (1, 4))]
    assert [line.split('\t')[0] for line in lines] == expected and len(expected) == 9
    assert lines[0].split('\t')[3] == str(tmp_path / expected[0])
    assert list(tmp_path.iterdir()) == []


def test_shards_split_the_catalog_deterministically() -> None:
    specs = expand_ids('all')
    assert len(specs) == 36
    parts = [shard_specs(specs, parse_shard(f'{k}/5')) for k in range(5)]
    ids = [s.id for part in parts for s in part]
    assert sorted(ids) == sorted(s.id for s in specs) and len(set(ids)) == 36
    assert [s.id for s in parts[1]] == [s.id for s in shard_specs(specs, (1, 5))]
    for bad in ('5/5', '-1/3', '1', 'a/b', '0/0'):
        with pytest.raises(ParameterError, match='--shard'):
            parse_shard(bad)


@pytest.mark.parametrize('argv, message', [
    (['--seq', 'terrain_snow_25'], 'is not in the catalog'),
    (['--seq', 'urban_fog_30'], 'is not in the catalog'),
    (['--seq', 'all', '--shard', '4/4'], '--shard'),
    (['--weather', 'rain=2', '--world', 'urban'], 'outside [0, 1]'),
    (['--weather', 'rain=0.5'], '--weather needs --world'),
    (['--seq', 'urban_default', '--max-frames', '0'], '--max-frames'),
    (['--seq', 'urban_default', '--rate', '0'], '--rate'),
    (['--seq', 'urban_default', '--rate', 'nan'], '--rate'),
    (['--seq', 'urban_default', '--epoch-ns', '-1'], '--epoch-ns'),
    (['--weather', 'snow=0.5,road_snow=0.5', '--world', 'terrain'], 'terrain has no roads'),
])
def test_bad_arguments_give_one_line_and_exit_2(argv: list[str], message: str,
                                                capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    assert cli.main([*argv, '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith('generate: error:')
    assert list(tmp_path.iterdir()) == []


def test_installed_executable_generates_custom_weather_and_refuses_to_overwrite(
        tmp_path: Path, ros_env: dict[str, str]) -> None:
    exe = installed_executable('generate')
    argv = [str(exe), '--world', 'terrain', '--weather', 'dust=0.5', '--name', 'dusty',
            '--out', str(tmp_path), '--max-frames', '2', '--width', '64', '--height', '48',
            '--no-progress', '--ros-args', '-p', 'ignored:=1']
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=ros_env)
    assert done.returncode == 0, done.stderr
    assert 'wrote' in done.stdout and (tmp_path / 'dusty' / 'airsim_rec.txt').is_file()
    seq = open_sequence(tmp_path / 'dusty')
    assert len(seq) == 2 and seq.meta.weather.dust == 0.5 and seq.meta.world == 'terrain'
    again = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=ros_env)
    assert again.returncode == 1
    assert len(again.stderr.strip().splitlines()) == 1 and 'already exists' in again.stderr


@pytest.mark.parametrize('selection', [['--seq', 'urban_default'],
                                       ['--seqs', 'urban_default,urban_fog_50,urban_rain',
                                        '--jobs', '2']])
def test_sigterm_discards_the_unfinished_sequence(tmp_path: Path, ros_env: dict[str, str],
                                                  selection: list[str]) -> None:
    """A cancelled SLURM/Kubernetes task (SIGTERM) cleans up like Ctrl-C: no temp folder.

    With ``--jobs`` the workers are stopped too, at once: none goes on to a queued sequence.
    """
    argv = [str(installed_executable('generate')), *selection, '--out',
            str(tmp_path), '--width', '64', '--height', '48', '--no-progress']
    # Own session: if the test fails, the whole group (pool workers too) is killed, so no
    # grandchild keeps the pipes open and hangs the test.
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while not any(tmp_path.glob('.urban_*.partial-*/images/*.png')):
            assert proc.poll() is None and time.monotonic() < deadline, proc.returncode
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130 and 'interrupted' in err, err
    assert list(tmp_path.iterdir()) == []


def test_parallel_jobs_generate_each_sequence(tmp_path: Path) -> None:
    code = subprocess.run(
        [sys.executable, '-m', 'vslam_weather_ros.cli.generate', '--seqs',
         'urban_default,terrain_default', '--jobs', '2', '--max-frames', '2', '--width', '64',
         '--height', '48', '--no-progress', '--out', str(tmp_path)],
        capture_output=True, text=True, timeout=180)
    assert code.returncode == 0, code.stderr
    for seq_id in ('urban_default', 'terrain_default'):
        assert len(open_sequence(tmp_path / seq_id)) == 2
