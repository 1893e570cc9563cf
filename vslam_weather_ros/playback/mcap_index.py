"""Where each message's bytes lie in an uncompressed MCAP file, so playback can ``pread`` them.

Why: the player publishes a bag's serialized messages as stored.  Reading them through
``rosbags`` costs ~3 ms of Python (holding the GIL) per 800x600 stereo frame: parse the chunk,
slice, copy.  The publish loop runs in the same process and needs the GIL too, so at a few
hundred frames/s reading and publishing take turns, and playback reached only ~0.55x of the
raw rclpy publish rate.  With the MCAP summary (chunk indexes) and the per-chunk message
indexes, every message's data is a known ``(offset, length)`` in the file; ``os.pread`` reads it
straight into a ``bytes`` object with the GIL released and nothing else to do.

Only uncompressed chunks can be addressed like this; for anything else (zstd/lz4 chunks, no
summary, several files, an unexpected record) :func:`index_messages` returns None and the
caller falls back to the ordinary reader.  Layouts follow the MCAP specification
(https://mcap.dev/spec): little-endian, records are ``opcode u8, length u64, body``.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import struct
from typing import BinaryIO, Optional

_OP_MESSAGE = 0x05
_OP_MESSAGE_INDEX = 0x07
_RECORD_HEAD = struct.Struct('<BQ')             # opcode, body length
_MESSAGE_HEAD = struct.Struct('<HIQQ')          # channel id, sequence, log time, publish time
#: Chunk body before its records: start/end time, uncompressed size, crc, compression string
#: (u32 length + bytes), records length.  With compression '' the string is just its length.
_CHUNK_PREFIX = _RECORD_HEAD.size + 8 + 8 + 8 + 4 + 4 + 8


@dataclass(frozen=True)
class MessageSpan:
    """One stored message: its topic, log time and where its serialized data lies in the file.

    Attributes:
        topic: topic name of the message's channel.
        log_time_ns: MCAP log time (what rosbag2 orders by).
        offset: file offset of the first byte of the serialized (CDR) message.
        length: number of bytes.
        order: position in the file, to order messages with equal log times as stored.
    """

    topic: str
    log_time_ns: int
    offset: int
    length: int
    order: int


def mcap_file(path: Path) -> Optional[Path]:
    """The single ``.mcap`` file of a bag (a bare file or a rosbag2 directory), else None."""
    if path.is_file():
        return path if path.suffix == '.mcap' else None
    files = sorted(path.glob('*.mcap'))
    return files[0] if len(files) == 1 else None


def index_messages(path: Path) -> Optional[list[MessageSpan]]:
    """Every message of ``path`` (a ``.mcap`` file) in log-time order, or None if not addressable.

    Reads the summary and the message index records only (a few kB per chunk), never the data.
    """
    from mcap.reader import make_reader  # the writer's sibling library; already a dependency

    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
            if summary is None or not summary.chunk_indexes:
                return None
            if any(ci.compression for ci in summary.chunk_indexes):
                return None
            topics = {cid: ch.topic for cid, ch in summary.channels.items()}
            spans: list[MessageSpan] = []
            for chunk in summary.chunk_indexes:
                records_at = chunk.chunk_start_offset + _CHUNK_PREFIX
                for channel_id, index_at in chunk.message_index_offsets.items():
                    if channel_id not in topics:
                        return None
                    for log_time, rel in _read_message_index(stream, index_at, channel_id):
                        span = _message_span(stream, records_at + rel, channel_id,
                                             topics[channel_id], len(spans))
                        if span is None or span.log_time_ns != log_time:
                            return None
                        spans.append(span)
    except (OSError, ValueError, struct.error):
        return None
    spans.sort(key=lambda s: (s.log_time_ns, s.offset))
    return spans


def _read_message_index(stream: BinaryIO, at: int, channel_id: int) -> list[tuple[int, int]]:
    """``(log_time, offset in the chunk's records)`` pairs of one MessageIndex record."""
    stream.seek(at)
    opcode, _length = _RECORD_HEAD.unpack(stream.read(_RECORD_HEAD.size))
    found_channel, size = struct.unpack('<HI', stream.read(6))
    if opcode != _OP_MESSAGE_INDEX or found_channel != channel_id or size % 16:
        raise ValueError('unexpected message index record')
    flat = struct.unpack(f'<{size // 8}Q', stream.read(size))
    return list(zip(flat[0::2], flat[1::2]))


def _message_span(stream: BinaryIO, at: int, channel_id: int, topic: str,
                  order: int) -> Optional[MessageSpan]:
    stream.seek(at)
    head = stream.read(_RECORD_HEAD.size + _MESSAGE_HEAD.size)
    opcode, length = _RECORD_HEAD.unpack_from(head)
    found_channel, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(head, _RECORD_HEAD.size)
    if opcode != _OP_MESSAGE or found_channel != channel_id or length < _MESSAGE_HEAD.size:
        return None
    return MessageSpan(topic, log_time, at + len(head), length - _MESSAGE_HEAD.size, order)


def read_span(fd: int, span: MessageSpan) -> bytes:
    """The stored bytes of ``span`` (``os.pread``: no shared file position, GIL released)."""
    data = os.pread(fd, span.length, span.offset)
    if len(data) != span.length:
        raise OSError(f'short read at offset {span.offset}: {len(data)} of {span.length} bytes')
    return data
