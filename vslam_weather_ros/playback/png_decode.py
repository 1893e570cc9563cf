"""A fast path for decoding the PNGs this package writes; everything else goes to OpenCV.

Why: PNG playback is bound by decoding (two 800x600 PNGs per stereo frame).  Our writer
(``formats/png.py``) always stores 8-bit RGB, not interlaced, with the *Sub* filter on every
row, in one zlib stream.  Undoing exactly that is a libdeflate inflate into a buffer of the
known size (~1.3 ms at 800x600, GIL released) plus one cumulative sum mod 256 along each row
(~0.8 ms): ~2.1 ms against OpenCV's ~3.8 ms for the same file.  Any other file (other filters,
colour types, bit depths, interlacing, no ``deflate``) returns None here and is decoded by
OpenCV, which stays the reference: a test checks both give the same pixels.  zlib's Adler-32
check still guards the pixel data; chunk CRCs are not checked (a damaged chunk header fails the
parse and falls back to OpenCV, which reports it).
"""

from __future__ import annotations

import struct
from typing import Optional

import numpy as np

try:
    import deflate as _inflater
except ImportError:  # pragma: no cover - without deflate OpenCV is as fast as zlib here
    _inflater = None

_SIGNATURE = b'\x89PNG\r\n\x1a\n'
_HEAD = struct.Struct('>I4s')
_IHDR = struct.Struct('>IIBBBBB')
_FILTER_NONE, _FILTER_SUB = 0, 1
#: Deflate expands at most ~1032x: a header that claims more is damaged (and the buffer for it
#: is allocated up front), so such a file goes to OpenCV, which reports it.
_MAX_INFLATE_RATIO = 1032


def decode_rgb8(data: bytes) -> Optional[np.ndarray]:
    """HxWx3 uint8 RGB of a PNG in our writer's layout, or None to let a general decoder try."""
    if _inflater is None or not data.startswith(_SIGNATURE):
        return None
    pos, size = len(_SIGNATURE), None
    idat: list[bytes] = []
    try:
        while pos + _HEAD.size <= len(data):
            length, kind = _HEAD.unpack_from(data, pos)
            body = data[pos + _HEAD.size:pos + _HEAD.size + length]
            pos += _HEAD.size + length + 4  # + CRC
            if kind == b'IHDR':
                width, height, depth, colour, method, filtering, interlace = _IHDR.unpack(body)
                if (depth, colour, method, filtering, interlace) != (8, 2, 0, 0, 0):
                    return None
                size = (height, width)
            elif kind == b'IDAT':
                idat.append(body)
            elif kind == b'IEND':
                break
        if size is None or not idat:
            return None
        height, width = size
        stream = b''.join(idat) if len(idat) > 1 else idat[0]
        expected = height * (1 + 3 * width)
        if expected > _MAX_INFLATE_RATIO * len(stream) + 64:
            return None
        raw = _inflater.zlib_decompress(stream, expected)
    except (struct.error, ValueError, _inflater.DeflateError):
        return None
    if len(raw) != expected:
        return None
    rows = np.frombuffer(raw, np.uint8).reshape(height, 1 + 3 * width)
    filters = rows[:, 0]
    pixels = rows[:, 1:].reshape(height, width, 3)
    if np.all(filters == _FILTER_SUB):
        return np.cumsum(pixels, axis=1, dtype=np.uint8)  # wraps mod 256, as the filter does
    if np.all(filters == _FILTER_NONE):
        return pixels.copy()
    return None
