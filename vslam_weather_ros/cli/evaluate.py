"""``ros2 run vslam_weather_ros evaluate --gt ID|PATH --est FILE|BAG [--out DIR]``.

Scores an estimated trajectory against a sequence's ground truth with the metrics of
:mod:`vslam_weather_ros.evaluation.metrics`, prints a short summary and writes JSON, CSV and PNG
plots.  A core CLI: no rclpy, so it also runs where ROS is not installed.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
import sys
from typing import Sequence

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.cli.common import cli_argv, print_error
from vslam_weather_ros.errors import EvaluationError, VslamWeatherError
from vslam_weather_ros.evaluation import gate
from vslam_weather_ros.evaluation.metrics import evaluate, EvaluationConfig, EvaluationResult
from vslam_weather_ros.evaluation.report import format_summary, write_report
from vslam_weather_ros.evaluation.trajectory import (
    EST_FRAMES, load_trajectory, optical_to_base, parse_tf_frames, read_bag, Trajectory)
from vslam_weather_ros.topics import TOPICS

PROG = 'evaluate'


def load_ground_truth(spec: str, *, data_root: str | None = None,
                      topic: str = TOPICS.odom) -> Trajectory:
    """``spec`` is a path (native folder, bag, TUM/CSV file) or an id under the data root."""
    path = Path(spec)
    if path.exists():
        if path.is_dir() and (path / 'metadata.yaml').is_file() or path.suffix == '.mcap':
            return read_bag(path, topic)
        return load_trajectory(path)
    if '/' in spec or spec.startswith('.'):
        raise EvaluationError(f'ground truth {spec}: no such file or folder')
    from vslam_weather_ros.paths import data_root as resolve_root, resolve_sequence

    located = resolve_sequence(spec, resolve_root(data_root))
    if located.kind == 'bag':
        return read_bag(located.path, topic)
    return load_trajectory(located.path)


def ground_truth_rig(spec: str, *, data_root: str | None = None) -> StereoRig:
    """The rig of the ground-truth sequence (its ``sequence.yaml``), else the paper's."""
    from vslam_weather_ros.formats.native import open_sequence
    from vslam_weather_ros.paths import data_root as resolve_root, locate

    path = Path(spec)
    if not path.exists() and '/' not in spec:
        located = locate(spec, resolve_root(data_root))
        path = located.path if located is not None else path
    if path.is_dir() and (path / 'airsim_rec.txt').is_file():
        return open_sequence(path).rig
    return StereoRig()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description='Score an estimated trajectory against ground truth '
        '(paper metric, ATE, RPE, drift, coverage).')
    parser.add_argument('--gt', required=True, metavar='ID|PATH',
                        help='sequence id (under the data root), native sequence folder, bag, '
                        'or TUM/CSV file')
    parser.add_argument('--est', required=True, metavar='FILE|BAG',
                        help='estimate: TUM file, CSV, rosbag2 folder or .mcap')
    parser.add_argument('--est-frame', choices=EST_FRAMES, default='base_link',
                        help='what --est describes: the car (map->base_link, default) or the '
                        "left camera's optical frame (T_w_c in the first camera frame, as "
                        "ORB-SLAM3's CameraTrajectory.txt), converted through the rig")
    parser.add_argument('--topic', default=None,
                        help='pose topic in an estimate bag (default: the only '
                        'Odometry/PoseStamped topic; with --tf: /tf)')
    parser.add_argument('--tf', metavar='PARENT:CHILD', default=None,
                        help="the estimate is this transform of the bag's TF topic, e.g. "
                        'map:camera_link for a SLAM node that publishes its pose only on /tf '
                        "(a direct transform, not a chain; the camera's optical frame with "
                        '--est-frame left_optical)')
    parser.add_argument('--gt-topic', default=TOPICS.odom,
                        help='ground-truth topic when --gt is a bag (default %(default)s)')
    parser.add_argument('--out', type=Path, default=None,
                        help='folder for metrics.json, per_frame.csv and plots')
    parser.add_argument('--data-root', default=None,
                        help='where sequence ids are looked up ($VSLAM_WEATHER_DATA, XDG)')
    parser.add_argument('--tolerance-ms', type=float, default=10.0,
                        help='max stamp difference for association (default %(default)s ms)')
    parser.add_argument('--offset-ms', type=float, default=0.0,
                        help='added to the estimate stamps before association')
    parser.add_argument('--rpe-deltas', default='1,10,100', metavar='M[,M...]',
                        help='RPE path distances in metres (default %(default)s)')
    parser.add_argument('--sim3', action='store_true',
                        help='ATE with Sim(3) (scale-correcting) alignment, e.g. for monocular')
    parser.add_argument('--crop', action='store_true',
                        help="score only the ground truth within the estimate's time span")
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    ci = parser.add_argument_group('CI gate', 'exit 1 (one line naming what failed) when a '
                                   'limit is exceeded, 0 when all hold')
    ci.add_argument('--fail-above', metavar='METRIC=LIMIT[,...]',
                    help=f'largest values that pass, e.g. mean=2.0,ate_rmse=1.5; metrics: '
                    f'{", ".join(gate.METRICS)} (m; drift in m/100m)')
    ci.add_argument('--min-coverage', type=float, metavar='FRACTION',
                    help='smallest share of ground-truth frames with a pose, e.g. 0.9')
    return parser


def _gate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> gate.Gate:
    """The CI limits; a bad spec is a usage error (exit 2), like any bad flag."""
    limits: dict[str, float] = {}
    if args.fail_above is not None:
        try:
            limits = gate.parse_fail_above(args.fail_above)
        except EvaluationError as err:
            parser.error(f'--fail-above: {err}')
    try:
        return gate.Gate(limits, args.min_coverage)
    except EvaluationError as err:
        parser.error(f'--min-coverage: {err}')
    raise AssertionError('unreachable')


def _config(args: argparse.Namespace, parser: argparse.ArgumentParser) -> EvaluationConfig:
    try:
        deltas = tuple(float(x) for x in args.rpe_deltas.split(',') if x.strip())
    except ValueError:
        parser.error(f'--rpe-deltas {args.rpe_deltas!r}: expected metres like 1,10,100')
    if args.tolerance_ms < 0:
        parser.error(f'--tolerance-ms {args.tolerance_ms}: must be >= 0')
    try:
        return EvaluationConfig(tolerance_ns=int(round(args.tolerance_ms * 1e6)),
                                offset_ns=int(round(args.offset_ms * 1e6)), rpe_deltas_m=deltas,
                                correct_scale=args.sim3, crop_to_estimate=args.crop)
    except EvaluationError as err:
        parser.error(str(err))
    raise AssertionError('unreachable')


@dataclass(frozen=True)
class EvaluateRun:
    result: EvaluationResult
    files: dict[str, Path]


def run(args: argparse.Namespace, config: EvaluationConfig) -> EvaluateRun:
    gt = load_ground_truth(args.gt, data_root=args.data_root, topic=args.gt_topic)
    tf_frames = parse_tf_frames(args.tf) if args.tf else None
    est = load_trajectory(args.est, topic=args.topic, tf_frames=tf_frames)
    if args.est_frame == 'left_optical':
        est = optical_to_base(est, ground_truth_rig(args.gt, data_root=args.data_root))
    result = evaluate(gt, est, config)
    files: dict[str, Path] = {}
    if args.out is not None:
        title = f'{Path(args.gt).name} vs {Path(args.est).name}'
        files = write_report(args.out, result, title=title,
                             extra={'ground_truth': args.gt, 'estimate': str(args.est)},
                             plots=not args.no_plots)
    return EvaluateRun(result, files)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(cli_argv(argv))
    config = _config(args, parser)
    limits = _gate(args, parser)
    try:
        outcome = run(args, config)
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    print(format_summary(outcome.result), flush=True)
    for kind, path in outcome.files.items():
        print(f'wrote {kind}: {path}')
    if limits.active:
        failed = gate.check(outcome.result, limits)
        if failed is not None:
            print(f'{PROG}: gate failed: {failed}', file=sys.stderr, flush=True)
            return 1
        print(f'{PROG}: gate passed: {gate.describe(outcome.result, limits)}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
