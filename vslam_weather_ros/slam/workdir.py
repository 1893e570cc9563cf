"""Scratch folders that name their owner's pid, so a SIGKILLed owner's leftovers get removed.

``tempfile.TemporaryDirectory`` cleans up on ``close``, at exit and on garbage collection, but
nothing of the owner runs after a SIGKILL (a test's kill, the OOM killer, launch's last
escalation): its folder stays in ``/tmp`` for good.  Here the folder is
``<tmp>/<prefix><pid>_<random>``, and every new one first removes the folders of that prefix
whose pid no longer runs.  A reused pid only delays a removal; a folder of a live process is
never touched.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import tempfile


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale(prefix: str, parent: Path | None = None) -> list[Path]:
    """Remove ``<parent>/<prefix><pid>_*`` folders of pids that are gone; returns them."""
    parent = Path(parent or tempfile.gettempdir())
    pattern = re.compile(re.escape(prefix) + r'(\d+)_')
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or not entry.is_dir(follow_symlinks=False):
            continue
        if _pid_running(int(match.group(1))):
            continue
        shutil.rmtree(entry.path, ignore_errors=True)
        removed.append(Path(entry.path))
    return removed


def owned_temp_dir(prefix: str, parent: Path | None = None) -> tempfile.TemporaryDirectory:
    """A ``TemporaryDirectory`` named after this pid, once the dead owners' ones are gone."""
    remove_stale(prefix, parent)
    return tempfile.TemporaryDirectory(prefix=f'{prefix}{os.getpid()}_', dir=parent)
