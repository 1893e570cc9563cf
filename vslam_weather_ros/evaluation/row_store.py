"""One finished sweep row per sequence folder, so a long sweep can pick up where it stopped.

A whole-catalog ORB-SLAM3 sweep at three runs per sequence takes hours on two cores; losing it
all to one killed terminal or a full disk at sequence 30 is what ``sweep --resume`` prevents.
Each sequence folder of the report gets ``row.json``: the row and the settings that produced
it.  A row is reused only under the same settings (a different SLAM, run count, frame count,
image size, world seed or vocabulary would make the table mix incomparable rows).
"""

from __future__ import annotations

from dataclasses import asdict, fields, MISSING
import json
from pathlib import Path
from typing import Any, Mapping

from vslam_weather_ros.evaluation.report import atomic_write_text, json_safe
from vslam_weather_ros.evaluation.table import SweepRow

ROW_FILE = 'row.json'


def save_row(seq_dir: Path, row: SweepRow, settings: Mapping[str, Any]) -> Path:
    """Write ``seq_dir/row.json`` atomically (a kill mid-write leaves no half row)."""
    path = seq_dir / ROW_FILE
    payload = {'settings': dict(settings), 'row': asdict(row)}
    atomic_write_text(path, json.dumps(json_safe(payload), indent=2, allow_nan=False) + '\n')
    return path


def load_saved(seq_dir: Path) -> tuple[SweepRow, dict[str, Any]] | None:
    """The row saved in ``seq_dir`` and the settings it was made under, whatever they are."""
    path = seq_dir / ROW_FILE
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(payload, dict) or not isinstance(payload.get('settings'), dict):
        return None
    values = payload.get('row')
    if not isinstance(values, dict) or not _row_fields_fit(values):
        return None
    return SweepRow(**values), payload['settings']


def _row_fields_fit(values: Mapping[str, Any]) -> bool:
    """Every field of ``values`` is a row field and every required one is there.

    A field added to :class:`SweepRow` later (with its default: unknown) leaves the rows saved
    before readable; each whole-route ORB-SLAM3 row took ~20 min.
    """
    known = {f.name for f in fields(SweepRow)}
    required = {f.name for f in fields(SweepRow)
                if f.default is MISSING and f.default_factory is MISSING}
    return set(values) <= known and required <= set(values)


def load_row(seq_dir: Path, settings: Mapping[str, Any]) -> SweepRow | None:
    """The row saved in ``seq_dir`` under exactly ``settings``, else None (rerun it)."""
    saved = load_saved(seq_dir)
    if saved is None or saved[1] != json_safe(dict(settings)):
        return None
    return saved[0]


def settings_changes(saved: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    """``name saved -> wanted`` for each setting that differs (``unset`` where one lacks it)."""
    wanted = json_safe(dict(wanted))
    return [f'{name} {saved.get(name, "unset")} -> {wanted.get(name, "unset")}'
            for name in sorted(set(saved) | set(wanted)) if saved.get(name) != wanted.get(name)]
