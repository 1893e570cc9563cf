"""Every catalog id generates (a few small frames) and plays: the 36 sequences end to end."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
import subprocess
from test.helpers import installed_executable

import numpy as np
import pytest
from vslam_weather_ros.catalog import CATALOG
from vslam_weather_ros.formats.native import open_sequence

FRAMES = 2


@pytest.fixture(scope='module')
def catalog_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('catalog')
    result = subprocess.run(
        [str(installed_executable('generate')), '--seq', 'all', '--max-frames', str(FRAMES),
         '--width', '160', '--height', '120', '--jobs', '2', '--out', str(out), '--no-progress'],
        capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert result.returncode == 0, result.stderr
    return out


def test_every_id_generates_with_its_weather(catalog_root: Path) -> None:
    digests = set()
    reference: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # world -> (last pose, stamps)
    for spec in CATALOG:
        seq = open_sequence(catalog_root / spec.id)
        assert len(seq) == FRAMES, spec.id
        assert seq.meta is not None and seq.meta.weather == spec.weather, spec.id
        assert seq.meta.world == spec.world
        left, _ = seq.read_images(FRAMES - 1)
        digests.add(hashlib.sha256(left.tobytes()).hexdigest())
        body = seq.records[-1].T_ned_body
        pose = np.concatenate([body.position, body.quat_wxyz])
        ref_pose, ref_stamps = reference.setdefault(spec.world, (pose, seq.stamps_ns))
        assert np.array_equal(ref_pose, pose), f'{spec.id}: pose differs from its world'
        assert np.array_equal(ref_stamps, seq.stamps_ns), f'{spec.id}: stamps differ'
    assert len(digests) == len(CATALOG), 'two weathers rendered the same pixels'


def test_every_id_plays(catalog_root: Path, ros_env: dict[str, str]) -> None:
    player = str(installed_executable('player'))
    for spec in CATALOG:
        result = subprocess.run([player, '--seq', spec.id, '--data-root', str(catalog_root),
                                 '--rate', '0'], capture_output=True, text=True, timeout=60,
                                env=ros_env)
        assert result.returncode == 0, f'{spec.id}: {result.stderr}'
        assert f'published {FRAMES} frames' in result.stdout + result.stderr, spec.id
