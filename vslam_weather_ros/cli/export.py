"""``ros2 run vslam_weather_ros export --seq ID|--path P --to mcap|native|euroc|tum [--out DIR]``.

Converts a sequence (native folder or bag) into a rosbag2 MCAP directory, a native folder, an
EuRoC stereo folder (ORB-SLAM3's ``stereo_euroc``) or a TUM ground-truth file.  The output is
``DIR/NAME`` (default ``DIR``: the data root for ``--seq``, the input's folder for ``--path``;
default ``NAME``: ``<id>_bag``, ``<id>``, ``<id>_euroc``, ``<id>.tum.txt``); it is written under
a temporary name and renamed at the end, and an existing output is never touched.
A core CLI: no rclpy.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Sequence

from tqdm import tqdm

from vslam_weather_ros.cli.common import cli_argv, print_error
from vslam_weather_ros.errors import ExportError, VslamWeatherError
from vslam_weather_ros.export import default_output, export, ExportResult, open_source, Target
from vslam_weather_ros.formats.bag import BagOptions
from vslam_weather_ros.formats.tum import POSES

PROG = 'export'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description='Convert a sequence to rosbag2 MCAP, native, EuRoC or TUM.')
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument('--seq', metavar='ID', help='sequence id under the data root')
    src.add_argument('--path', type=Path, metavar='P',
                     help='a native sequence folder, a rosbag2 directory or a .mcap file')
    src.add_argument('--repair', type=Path, metavar='BAG',
                     help='copy a killed recording (no summary, no metadata.yaml) into a '
                     'complete bag BAG_repaired (or --out/--name); BAG is left as it is')
    parser.add_argument('--to', choices=[t.value for t in Target],
                        help='output format (required unless --repair)')
    parser.add_argument('--out', type=Path, metavar='DIR', default=None,
                        help='folder to write into (default: data root for --seq, the '
                        "input's folder for --path)")
    parser.add_argument('--name', default=None,
                        help='output name inside DIR (default <id>_bag, <id>, <id>_euroc, '
                        '<id>.tum.txt)')
    parser.add_argument('--data-root', default=None,
                        help='where --seq ids are looked up ($VSLAM_WEATHER_DATA, XDG)')
    parser.add_argument('--compression', choices=('none', 'zstd'), default='none',
                        help='MCAP chunk compression (default %(default)s)')
    parser.add_argument('--qos', choices=('reliable', 'best_effort'), default='reliable',
                        help='offered QoS recorded for the stream topics (default %(default)s)')
    parser.add_argument('--tum-pose', choices=POSES, default='base',
                        help='TUM pose: base_link in map (default) or the left optical frame')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def run(args: argparse.Namespace) -> ExportResult:
    if args.seq is not None:
        from vslam_weather_ros.paths import data_root, resolve_sequence

        root = data_root(args.data_root)
        in_path = resolve_sequence(args.seq, root).path
        out_dir = args.out if args.out is not None else root
    else:
        in_path = args.path
        if not in_path.exists():
            raise ExportError(f'--path {in_path}: no such file or folder')
        out_dir = args.out if args.out is not None else in_path.resolve().parent
    source = open_source(in_path)
    target = Target(args.to)
    if out_dir.exists() and not out_dir.is_dir():
        raise ExportError(f'--out {out_dir} is not a folder')
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(f'--out {out_dir}: cannot create folder: {err.strerror}') from err
    out = out_dir / args.name if args.name else default_output(source, target, out_dir)
    if out.resolve() == Path(in_path).resolve():
        raise ExportError(f'output {out} is the input; choose another --out or --name')
    bar = tqdm(total=source.count, unit='frame', desc=f'{PROG} {target.value}',
               disable=args.no_progress or None, file=sys.stderr)
    try:
        return export(source, target, out, bag_options=BagOptions(
            compression=args.compression, flush_interval_s=0.0), qos_reliability=args.qos,
            tum_pose=args.tum_pose, progress=bar.update)
    finally:
        bar.close()


def repair(args: argparse.Namespace) -> int:
    from vslam_weather_ros.formats.bag_repair import repair_bag

    out = None
    if args.out is not None or args.name is not None:
        folder = args.out if args.out is not None else args.repair.parent
        out = folder / (args.name or f'{args.repair.name}_repaired')
    try:
        result = repair_bag(args.repair, out)
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    note = '' if not result.complete else ' (the input was complete already)'
    print(f'wrote repaired bag: {result.path} ({result.messages} messages on {result.topics} '
          f'topics){note}', flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(cli_argv(argv))
    if args.repair is not None:
        return repair(args)
    if args.to is None:
        parser.error('the following arguments are required: --to')
    try:
        result = run(args)
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    extra = f', {result.messages} messages' if result.messages else ''
    dropped = f', {result.dropped} incomplete frames dropped' if result.dropped else ''
    print(f'wrote {result.target.value}: {result.path} ({result.frames} frames{extra}{dropped})',
          flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
