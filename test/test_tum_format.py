"""One TUM line format for every writer: exports, SLAM estimates, the VO/ORB-SLAM3 nodes.

The export wrote ``repr`` floats and the evaluation ``%.9f``; now both go through
``formats.tum.format_line``, so any TUM file of this package reads back to the same floats
it was written from, whichever reader (the export's or the evaluation's) reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vslam_weather_ros.errors import EvaluationError, SequenceError
from vslam_weather_ros.evaluation import trajectory
from vslam_weather_ros.formats import tum
from vslam_weather_ros.frames import Pose


def _awkward_trajectory() -> trajectory.Trajectory:
    """Values %.9f would round: tiny, large, negative, unnormalised, and a negative stamp."""
    rng = np.random.default_rng(7)
    positions = rng.normal(size=(5, 3)) * np.array([1e-10, 1e4, 3.0])
    quats = rng.normal(size=(5, 4))
    stamps = np.array([-1_500_000_001, 0, 33_333_333, 10**18 + 1, 10**18 + 33_333_334])
    return trajectory.Trajectory(stamps, positions, quats)


def test_evaluation_writer_and_both_readers_are_exact(tmp_path: Path) -> None:
    traj = _awkward_trajectory()
    path = trajectory.write_tum(tmp_path / 'est.txt', traj)
    back = trajectory.read_tum(path)
    np.testing.assert_array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_array_equal(back.positions_m, traj.positions_m)
    # Trajectory normalises its quaternions, so a reread may move them by an ulp; %.9f moved
    # them by up to 5e-10.
    np.testing.assert_allclose(back.quats_wxyz, traj.quats_wxyz, rtol=0, atol=1e-15)
    poses = list(tum.read_tum(path))
    assert [s for s, _ in poses] == traj.stamps_ns.tolist()
    np.testing.assert_array_equal(np.array([p.position for _, p in poses]), traj.positions_m)
    assert not list(tmp_path.glob('.*partial*'))


def test_incremental_writer_writes_what_the_export_writes(tmp_path: Path) -> None:
    traj = _awkward_trajectory()
    with trajectory.TumWriter(tmp_path / 'vo.txt') as writer:
        for stamp, p, q in zip(traj.stamps_ns, traj.positions_m, traj.quats_wxyz):
            writer.write(int(stamp), p, q)
    tum.write_tum(tmp_path / 'export.txt', ((int(s), Pose(p, q)) for s, p, q in
                                            zip(traj.stamps_ns, traj.positions_m,
                                                traj.quats_wxyz)))
    assert (tmp_path / 'vo.txt').read_text() == (tmp_path / 'export.txt').read_text()


@pytest.mark.parametrize('line, why', [('1.0 2 3 4 5 6 7', 'expected 8 values'),
                                       ('1.0 2 3 4 x 6 7 8', 'not numeric')])
def test_a_bad_line_names_file_line_and_what_is_wrong(tmp_path: Path, line: str,
                                                      why: str) -> None:
    path = tmp_path / 'bad.txt'
    path.write_text(f'{tum.HEADER}\n0.0 0 0 0 0 0 0 1\n\n{line}\n')
    with pytest.raises(EvaluationError, match=rf'bad.txt:4: {why}'):
        trajectory.read_tum(path)
    with pytest.raises(SequenceError, match=rf'bad.txt:4: {why}'):
        list(tum.read_tum(path))


def test_commas_separate_like_spaces() -> None:
    stamp, position, quat = tum.parse_line('1.5,1,2,3,0,0,0,1')
    assert stamp == 1_500_000_000
    assert position.tolist() == [1.0, 2.0, 3.0] and quat.tolist() == [1.0, 0.0, 0.0, 0.0]
