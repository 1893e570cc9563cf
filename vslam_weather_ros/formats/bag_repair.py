"""Restore a bag whose recorder was killed (SIGKILL, power loss): a complete copy beside it.

Only SIGKILL (``ros2 launch``'s last resort, 10 s after its SIGINT) or a crash leaves a bag
unfinished: chunks up to the last flush are on disk, but there is no MCAP summary/footer and
no ``metadata.yaml``, so ``ros2 bag info`` and readers that need the summary (``mcap``'s
``make_reader``, rosbags) refuse it.  Our readers take the bare ``.mcap``, and so does this:
it streams every complete record (``mcap``'s stream reader, which stops at the torn end) into
a new bag written by :class:`~vslam_weather_ros.formats.bag.BagWriter`: same topics, types,
offered QoS, log times and serialized bytes, plus a summary and ``metadata.yaml``.  The input
is never modified.  ``ros2 bag reindex`` (rosbag2) rebuilds ``metadata.yaml`` in place where it
is installed; it is not on the PyPI wheels.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

from vslam_weather_ros.errors import SequenceError
from vslam_weather_ros.formats import bag as bagfmt
import yaml


@dataclass(frozen=True)
class RepairResult:
    path: Path
    messages: int
    topics: int
    complete: bool  # the input ended cleanly (it had a footer): nothing was torn


def _mcap_files(src: Path) -> list[Path]:
    if src.is_file() and src.suffix == '.mcap':
        return [src]
    if src.is_dir():
        files = sorted(src.glob('*.mcap'))
        if files:
            return files
    raise SequenceError(f'{src}: not a rosbag2 MCAP directory or .mcap file')


def _offered_qos(metadata: dict[str, str]) -> list[bagfmt.QosSpec]:
    try:
        profiles = yaml.safe_load(metadata.get('offered_qos_profiles', '') or '[]') or []
        return [bagfmt.QosSpec(p['reliability'], p['durability'], int(p['depth']),
                               p['history']) for p in profiles]
    except (KeyError, TypeError, ValueError, yaml.YAMLError, SequenceError):
        return []  # unreadable QoS metadata does not cost the messages


def repair_bag(src: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
               ) -> RepairResult:
    """Copy every readable message of ``src`` into a complete bag at ``out``.

    ``out`` defaults to ``<src>_repaired`` beside the input and must not exist.
    """
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    src = Path(src)
    files = _mcap_files(src)
    base = src if src.is_dir() else src.parent / src.stem
    target = Path(out) if out is not None else base.with_name(base.name + '_repaired')
    messages = 0
    complete = True
    with bagfmt.BagWriter(target, custom_data={'vslam_weather_ros.repaired_from':
                                               str(src)}) as writer:
        for file in files:  # ids are per file (a split bag has several)
            schemas: dict[int, str] = {}
            channels: dict[int, str] = {}
            ended = False
            try:
                for record in StreamReader(str(file), skip_magic=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                    elif isinstance(record, Channel):
                        if not writer.has_topic(record.topic):
                            _add_topic(writer, file, record.topic,
                                       schemas.get(record.schema_id, ''), record.metadata)
                        channels[record.id] = record.topic
                    elif isinstance(record, Message) and record.channel_id in channels:
                        writer.write(channels[record.channel_id], record.log_time, record.data)
                        messages += 1
                    elif isinstance(record, Footer):
                        ended = True
            except SequenceError:
                raise
            except Exception:  # noqa: BLE001 - the torn end of a killed recording
                pass
            complete = complete and ended
    return RepairResult(target, messages, len(writer.counts), complete)


def _add_topic(writer: bagfmt.BagWriter, file: Path, topic: str, msgtype: str,
               metadata: dict[str, str]) -> None:
    try:
        writer.add_topic(topic, msgtype, _offered_qos(dict(metadata)))
    except Exception as err:  # noqa: BLE001 - e.g. a message type rosbags does not know
        raise SequenceError(f'{file}: topic {topic}: {err}') from err
