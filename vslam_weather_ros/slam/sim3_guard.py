"""The LD_PRELOAD guard against ORB-SLAM3 1.0's Sim3 abort: built once, named for the child.

ORB-SLAM3 1.0 aborts the whole process (``SO3::exp failed! omega: -nan``) when a RANSAC sample
in ``Sim3Solver::ComputeSim3`` has exactly no rotation: a 0/0 that upstream fixed after the
release the ``orbslam3-python`` wheel links (UZ-SLAMLab/ORB_SLAM3 #608).  Our noise-free
renders reach it often enough to end most whole urban routes in rain or dust.  The wheel cannot
be rebuilt here, so ``sim3_guard.c`` (next to this file) is preloaded into the ORB-SLAM3 child:
it turns that one abort into a skipped RANSAC sample (one that scores no inlier, so the solver
draws the next, as after any poor sample), and leaves every other code path, and every run that
would not abort, exactly as it was (see the C file).

It needs a C compiler once; the library is cached under ``$XDG_CACHE_HOME/vslam_weather_ros/
orbslam3`` by the digest of its source.  Without a compiler ORB-SLAM3 runs unguarded and the
caller is told why (:attr:`GuardBuild.reason`).
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import os
from pathlib import Path
import shutil
import subprocess

from vslam_weather_ros.paths import cache_root

SOURCE = Path(__file__).with_name('sim3_guard.c')
#: What the guard writes to ORB-SLAM3's log each time it averts the abort (counted per run).
RESCUE_LINE = '[sim3_guard] ComputeSim3 abort averted'
#: The compiler used: ``$CC``, else ``cc``.
COMPILER_ENV = 'CC'


@dataclass(frozen=True)
class GuardBuild:
    """The built guard library, or why there is none (then ORB-SLAM3 runs unguarded)."""

    path: Path | None
    reason: str = ''


def library_name() -> str:
    digest = hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:12]
    return f'sim3_guard_{digest}.so'


def build_guard(cache: Path | None = None) -> GuardBuild:
    """The cached guard library, compiled first when this source has not been built yet."""
    cache = cache or cache_root('orbslam3')
    target = cache / library_name()
    if target.is_file():
        return GuardBuild(target)
    compiler = os.environ.get(COMPILER_ENV) or shutil.which('cc') or shutil.which('gcc')
    if not compiler:
        return GuardBuild(None, 'no C compiler (cc) to build it')
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return GuardBuild(None, f'cannot create {cache}: {err.strerror or err}')
    partial = target.with_name(f'.{target.name}.partial-{os.getpid()}')
    cmd = [compiler, '-O2', '-shared', '-fPIC', '-o', str(partial), str(SOURCE), '-ldl']
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as err:
        return GuardBuild(None, f'{compiler} failed: {err}')
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f'exit code {done.returncode}'])[-1]
        partial.unlink(missing_ok=True)
        return GuardBuild(None, f'{compiler} failed: {last}')
    partial.replace(target)  # atomic: a concurrent build of the same source writes the same file
    return GuardBuild(target)


def preload_env(library: Path, env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: ours) with ``library`` first in ``LD_PRELOAD``."""
    out = dict(os.environ if env is None else env)
    out['LD_PRELOAD'] = ' '.join(p for p in (str(library), out.get('LD_PRELOAD', '')) if p)
    return out


__all__ = ['GuardBuild', 'RESCUE_LINE', 'SOURCE', 'build_guard', 'library_name', 'preload_env']
