"""``ros2 run vslam_weather_ros generate``: make native sequences in the simulator.

Examples::

    generate --seq urban_default                      # one catalog id, into the data root
    generate --seqs urban_rain_25,terrain_fog_50 --out /data
    generate --seq all --jobs 2 --shard 0/4           # this machine's quarter of the 36
    generate --world urban --weather rain=0.5,road_wetness=0.25 --name my_seq
    generate --seq terrain_default --max-frames 300 --width 400 --height 300 --depth

Exit codes: 0 success (or nothing to do), 1 a sequence failed (exists, cannot be written,
world/route error), 2 bad arguments (unknown id, bad weather, bad shard).  A core CLI: no rclpy.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import signal
import sys
from typing import Sequence

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.catalog import custom_sequence, expand_ids, SequenceSpec
from vslam_weather_ros.cli.common import cli_argv, print_error
from vslam_weather_ros.errors import (CatalogError, ParameterError, SceneError,
                                      VslamWeatherError, WeatherError)
from vslam_weather_ros.generate import (generate_many, GenerationOptions, GenerationResult,
                                        parse_shard, shard_specs, sigterm_as_interrupt)
from vslam_weather_ros.sim.simulator import DEFAULT_EPOCH_NS, SimConfig
from vslam_weather_ros.weather import PARAMETER_NAMES, WeatherParams

PROG = 'generate'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Drive the paper's route in MuJoCo and write native sequences "
        '(airsim_rec.txt, camera_info.csv, images/, sequence.yaml).')
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument('--seq', metavar='ID',
                      help='a catalog id (urban_default, terrain_fog_50, ...), "all", '
                      '"urban" or "terrain" (every id of that world)')
    what.add_argument('--seqs', metavar='A,B,...', help='comma-separated catalog ids')
    what.add_argument('--weather', metavar='NAME=V,...',
                      help=f'free-form weather, values in [0, 1]; names: '
                      f'{", ".join(PARAMETER_NAMES)} (needs --world; --name recommended)')
    parser.add_argument('--world', choices=('urban', 'terrain'),
                        help='world for --weather')
    parser.add_argument('--name', help='sequence (folder) name for --weather')
    parser.add_argument('--out', type=Path, metavar='DIR', default=None,
                        help='parent folder (default: the data root, see --data-root)')
    parser.add_argument('--data-root', default=None,
                        help='data root (default $VSLAM_WEATHER_DATA or '
                        '$XDG_DATA_HOME/vslam_weather_ros)')
    parser.add_argument('--max-frames', type=int, default=None, metavar='N',
                        help='stop after N frames (default: the whole route)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace existing sequences (swapped in only when complete)')
    parser.add_argument('--skip-existing', action='store_true',
                        help='leave existing sequences alone (resume a batch)')
    parser.add_argument('--depth', action='store_true',
                        help='also write depth/ (uint16 PNG, millimetres, 0 = sky)')
    parser.add_argument('--seed', type=int, default=0, help='world seed (default %(default)s)')
    parser.add_argument('--width', type=int, default=800, help='image width (default 800)')
    parser.add_argument('--height', type=int, default=600, help='image height (default 600)')
    parser.add_argument('--rate', type=float, default=30.0, metavar='HZ',
                        help='captures per second of sim time (default %(default)s)')
    parser.add_argument('--epoch-ns', type=int, default=DEFAULT_EPOCH_NS,
                        help='stamp of frame 0 in ns (default %(default)s)')
    parser.add_argument('--png-level', type=int, default=1, choices=range(10), metavar='0-9',
                        help='PNG zlib level (default %(default)s: fast, ~10%% larger than 3)')
    parser.add_argument('--no-camera-processes', action='store_true',
                        help='render both cameras in this process (default: one process per '
                             'camera, ~1.3x faster on 2 free cores, slower on a loaded machine)')
    parser.add_argument('--jobs', type=int, default=1, metavar='N',
                        help='sequences generated in parallel processes (default 1)')
    parser.add_argument('--shard', default=None, metavar='K/N',
                        help='take every N-th id starting at K (0-based) of the sorted list: '
                        'a SLURM array / Kubernetes indexed Job runs one shard per task')
    parser.add_argument('--no-progress', action='store_true', help='no progress bars')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the ids this run (this shard) would generate, and exit')
    return parser


def _default_name(world: str, weather: WeatherParams) -> str:
    parts = [f'{name}{round(getattr(weather, name) * 100)}' for name in PARAMETER_NAMES
             if getattr(weather, name) > 0]
    return '_'.join([world, 'custom', *parts]) if parts else f'{world}_custom_clear'


def select(args: argparse.Namespace) -> list[SequenceSpec]:
    """The sequences the arguments name, this shard's share of them, in catalog order.

    Raises:
        CatalogError, WeatherError, ParameterError: bad ids, weather or shard (exit code 2).
    """
    if args.weather is not None:
        if args.world is None:
            raise ParameterError('--weather needs --world urban|terrain')
        weather = WeatherParams.parse(args.weather)
        specs = [custom_sequence(args.name or _default_name(args.world, weather), args.world,
                                 weather)]
    else:
        if args.world is not None or args.name is not None:
            raise ParameterError('--world and --name go with --weather, not --seq/--seqs')
        specs = expand_ids(args.seq if args.seq is not None else args.seqs)
    shard = parse_shard(args.shard) if args.shard is not None else None
    return shard_specs(specs, shard)


def options_from(args: argparse.Namespace) -> GenerationOptions:
    if args.max_frames is not None and args.max_frames < 1:
        raise ParameterError(f'--max-frames {args.max_frames} must be >= 1')
    if args.seed < 0:
        raise ParameterError(f'--seed {args.seed} must be >= 0')
    if args.jobs < 1:
        raise ParameterError(f'--jobs {args.jobs} must be >= 1')
    try:  # the simulator's own check, so the range has one definition
        SimConfig(world='urban', rate_hz=args.rate)
    except SceneError as err:
        raise ParameterError(f'--rate: {err}') from err
    if args.epoch_ns < 0:
        raise ParameterError(f'--epoch-ns {args.epoch_ns} must be >= 0 (ROS time starts at 0)')
    if args.overwrite and args.skip_existing:
        raise ParameterError('--overwrite and --skip-existing exclude each other')
    return GenerationOptions(seed=args.seed, rig=StereoRig.paper(args.width, args.height),
                             rate_hz=args.rate, epoch_ns=args.epoch_ns,
                             max_frames=args.max_frames, overwrite=args.overwrite,
                             skip_existing=args.skip_existing, write_depth=args.depth,
                             png_level=args.png_level,
                             camera_processes=not args.no_camera_processes)


def _report(result: GenerationResult) -> None:
    if result.skipped:
        print(f'skipped {result.sequence_id}: {result.path} exists', flush=True)
        return
    route = 'route complete' if result.route_completed else 'stopped early'
    print(f'wrote {result.path} ({result.frames} frames, {result.route_length_m:.1f} m, '
          f'{route}, {result.fps:.1f} frames/s)', flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(cli_argv(argv))
    try:
        specs = select(args)
        options = options_from(args)
    except (CatalogError, WeatherError, ParameterError) as err:
        print_error(PROG, err)
        return 2
    if not specs:
        print(f'{PROG}: shard {args.shard} has no sequences; nothing to do', flush=True)
        return 0
    from vslam_weather_ros.paths import data_root

    out_dir = args.out if args.out is not None else data_root(args.data_root)
    if args.dry_run:
        for spec in specs:
            print(f'{spec.id}\t{spec.world}\t{spec.weather.to_string()}\t{out_dir / spec.id}')
        return 0
    previous = sigterm_as_interrupt()
    try:
        outcome = generate_many(
            specs, out_dir, options, jobs=args.jobs, progress=not args.no_progress,
            on_result=_report,
            on_failure=lambda seq, why: print_error(PROG, f'{seq}: {why}'))
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted; unfinished sequences were discarded', file=sys.stderr,
              flush=True)
        return 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 1 if outcome.failures else 0


if __name__ == '__main__':
    sys.exit(main())
