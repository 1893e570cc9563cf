"""Where sequences live: one data root, resolved the same way by every executable.

Order: an explicit ``--data-root``, else ``$VSLAM_WEATHER_DATA``, else
``$XDG_DATA_HOME/vslam_weather_ros`` (``~/.local/share/vslam_weather_ros``).  A sequence is a
folder ``<root>/<id>`` in the native format, or a rosbag2 directory / ``.mcap`` file named
``<root>/<id>.mcap`` or ``<root>/<id>_bag``; the id is checked to be a plain name first, so it
can never point outside the root.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

from vslam_weather_ros.catalog import check_plain_name, parse_sequence_id
from vslam_weather_ros.errors import CatalogError, SequenceError

ENV_DATA_ROOT = 'VSLAM_WEATHER_DATA'


def default_data_root() -> Path:
    env = os.environ.get(ENV_DATA_ROOT)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get('XDG_DATA_HOME') or str(Path.home() / '.local' / 'share')
    return Path(xdg) / 'vslam_weather_ros'


def cache_root(kind: str) -> Path:
    """``$XDG_CACHE_HOME/vslam_weather_ros/<kind>`` (``~/.cache/...``): what can be rebuilt."""
    xdg = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(xdg) / 'vslam_weather_ros' / kind


def data_root(explicit: str | os.PathLike[str] | None = None) -> Path:
    return Path(explicit).expanduser() if explicit else default_data_root()


@dataclass(frozen=True)
class LocatedSequence:
    """A sequence found on disk: its id, where it is and in which form."""

    id: str
    path: Path
    kind: str  # 'native' | 'bag'


def is_native_sequence(path: Path) -> bool:
    """A folder with an ``airsim_rec.txt``: cheap enough to call on every entry of a root."""
    return path.is_dir() and (path / 'airsim_rec.txt').is_file()


def is_bag(path: Path) -> bool:
    """A bare ``.mcap`` file or a rosbag2 directory (``metadata.yaml``)."""
    return (path.is_file() and path.suffix == '.mcap') or (
        path.is_dir() and (path / 'metadata.yaml').is_file())


def candidates(root: Path, seq_id: str) -> list[Path]:
    """The places a sequence id may live under a root, in the order they are tried."""
    return [root / seq_id, root / f'{seq_id}.mcap', root / f'{seq_id}_bag', root / 'bags' / seq_id]


def locate(seq_id: str, root: Path) -> LocatedSequence | None:
    check_plain_name(seq_id)
    for path in candidates(root, seq_id):
        if is_native_sequence(path):
            return LocatedSequence(seq_id, path, 'native')
        if is_bag(path):
            return LocatedSequence(seq_id, path, 'bag')
    return None


def list_local(root: Path) -> dict[str, LocatedSequence]:
    """Every sequence present under the root, native folders and bags, by id."""
    found: dict[str, LocatedSequence] = {}
    entries = sorted(root.iterdir()) if root.is_dir() else []
    if (root / 'bags').is_dir():  # the last place :func:`candidates` looks
        entries += sorted(p for p in (root / 'bags').iterdir() if is_bag(p))
    for entry in entries:
        if entry.name.startswith('.'):
            continue  # temp folders of an unfinished write
        if is_native_sequence(entry):
            found.setdefault(entry.name, LocatedSequence(entry.name, entry, 'native'))
        elif is_bag(entry):
            name = entry.name.removesuffix('.mcap').removesuffix('_bag')
            found.setdefault(name, LocatedSequence(name, entry, 'bag'))
    return found


def _canonical_id(seq_id: str) -> str:
    """``urban_snow_0`` -> ``urban_snow`` (the folder ``generate`` writes); others unchanged."""
    try:
        return parse_sequence_id(seq_id).id
    except CatalogError:
        return seq_id


def resolve_sequence(seq_id: str, root: Path) -> LocatedSequence:
    """Find a sequence, or say in one line where we looked, what is there, how to get it.

    A catalog id is also looked up under its canonical name, so ``urban_rain_0`` finds the
    ``urban_rain`` folder that ``generate --seq urban_rain_0`` wrote.
    """
    located = locate(seq_id, root)
    canonical = _canonical_id(seq_id)
    if located is None and canonical != seq_id:
        located = locate(canonical, root)
    if located is not None:
        return located
    present = sorted(list_local(root))
    there = ', '.join(present[:8]) + (' ...' if len(present) > 8 else '') if present else 'nothing'
    looked = ', '.join(str(p.relative_to(root)) for p in candidates(root, seq_id))
    raise SequenceError(
        f'sequence {seq_id!r} not found under {root} (looked for {looked}); present: {there}; '
        'make it with '
        f'`ros2 run vslam_weather_ros generate --seq {seq_id} --out {root}` '
        f'or set --data-root / ${ENV_DATA_ROOT}')
