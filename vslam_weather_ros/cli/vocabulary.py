"""``ros2 run vslam_weather_ros vocabulary [--k 10 --levels 5 --world-seed 1] [--out FILE]``.

Builds (once; then from the cache) the DBoW2 ORB vocabulary ORB-SLAM3 needs, trained on renders
of another world seed than the sequences it tracks (:mod:`vslam_weather_ros.slam.vocabulary`),
and prints its path.  ``--check FILE`` validates a vocabulary (ours or an official
``ORBvoc.txt``) the way ORB-SLAM3's text loader reads it.  A core CLI: no rclpy, no ORB-SLAM3.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path
import shutil
import sys
from typing import Sequence

from vslam_weather_ros.cli.common import cli_argv, print_error
from vslam_weather_ros.errors import VslamWeatherError
from vslam_weather_ros.slam.vocabulary import (
    cache_dir, read_header, read_vocabulary, train, VocabularyParams)

PROG = 'vocabulary'
#: Above this size --check reads only the header (ORBvoc.txt is ~145 MB).
FULL_CHECK_BYTES = 20_000_000


def add_training_arguments(p: argparse.ArgumentParser) -> None:
    """The training parameters (shared by every command that may need to build one)."""
    d = VocabularyParams()
    g = p.add_argument_group('vocabulary training (when no --vocabulary FILE is given)')
    g.add_argument('--k', type=int, default=d.k, help='branching factor (default %(default)s)')
    g.add_argument('--levels', type=int, default=d.levels,
                   help='tree depth L (default %(default)s: up to k^L words)')
    g.add_argument('--world-seed', type=int, default=d.world_seed,
                   help='world seed of the training renders; keep it different from the '
                   "tracked sequences' seed (default %(default)s)")
    g.add_argument('--worlds', default=','.join(d.worlds),
                   help='worlds whose routes are rendered (default %(default)s)')
    g.add_argument('--pairs-per-world', type=int, default=d.pairs_per_world,
                   help='stereo pairs rendered per world (default %(default)s)')


def params_from_args(args: argparse.Namespace) -> VocabularyParams:
    known = {f.name for f in fields(VocabularyParams)}
    values = {'k': args.k, 'levels': args.levels, 'world_seed': args.world_seed,
              'worlds': tuple(w.strip() for w in args.worlds.split(',') if w.strip()),
              'pairs_per_world': args.pairs_per_world}
    return VocabularyParams(**{k: v for k, v in values.items() if k in known})


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Build and cache a DBoW2 ORB vocabulary for ORB-SLAM3 (text '
        'format of ORBvoc.txt), or check one.')
    add_training_arguments(p)
    p.add_argument('--out', type=Path, default=None,
                   help='also copy it to this file (must not exist)')
    p.add_argument('--rebuild', action='store_true', help='train again even if cached')
    p.add_argument('--check', type=Path, default=None, metavar='FILE',
                   help='only validate FILE as ORB-SLAM3 would load it')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(cli_argv(argv))
    try:
        if args.check is not None:
            big = args.check.is_file() and args.check.stat().st_size > FULL_CHECK_BYTES
            info = read_header(args.check) if big else read_vocabulary(args.check)
            extra = '' if big else f', {info.nodes - 1} nodes, {info.words} words'
            print(f'{args.check}: k={info.k} L={info.levels} scoring={info.scoring} '
                  f'weighting={info.weighting}{extra}')
            return 0
        if args.out is not None and args.out.exists():
            raise VslamWeatherError(f'--out {args.out} exists; refusing to overwrite it')
        params = params_from_args(args)
        path = cache_dir() / params.cache_name()
        if args.rebuild or not path.is_file():
            def say(msg: str) -> None:
                print(f'{PROG}: {msg}', file=sys.stderr, flush=True)
            say(f'training {path.name} from renders of world seed {params.world_seed} '
                f'({", ".join(params.worlds)})')
            result = train(params, path, progress=say)
            say(f'{result.words} words, {result.nodes - 1} nodes; renders + ORB '
                f'{result.render_s:.1f} s, clustering {result.cluster_s:.1f} s')
        if args.out is not None:
            tmp = args.out.with_name(f'.{args.out.name}.partial')
            shutil.copyfile(path, tmp)
            tmp.replace(args.out)
            path = args.out
    except VslamWeatherError as err:
        print_error(PROG, err)
        return 1
    print(path, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
