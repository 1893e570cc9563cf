"""Fast, deterministic PNG encoding for the sequence writers (RGB8 and 16-bit grey).

Why not ``cv2.imencode``: at 800x600 libpng + zlib level 1 costs 16-23 ms per RGB image on this
CPU, as much as rendering the camera, so generation was bound by PNG encoding.  A PNG is a
small container around a zlib stream of filtered rows; this module writes the container itself
and filters in numpy (PNG filter *Sub* on every row, ~0.2 ms: one vectorised subtraction), and
compresses with Intel ISA-L (``isal``) for levels 1-3, which is ~5x faster than zlib at the
same size (measured 2.5 ms / 357 kB vs zlib's 12 ms / 365 kB on an urban frame, see
``docs/simulation.md``).  Levels 0 and 4-9, or a machine without ``isal``, use the standard
library's zlib on the same filtered rows.  Every reader (OpenCV, libpng, Pillow, rosbags tools)
decodes the result; the bytes are a pure function of (pixels, level, compressor version).
"""

from __future__ import annotations

import struct
import threading
import zlib

import numpy as np

try:  # optional accelerator: pinned in requirements-core.txt, fall back to zlib without it
    from isal import isal_zlib as _isal_zlib
except ImportError:  # pragma: no cover - exercised only on machines without isal
    _isal_zlib = None

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
#: PNG colour types used here: 0 = greyscale, 2 = truecolour (RGB).
_GREY, _RGB = 0, 2
#: PNG row filter type 1 (Sub): each byte minus the byte one pixel to its left, mod 256.
_FILTER_SUB = 1
#: ISA-L's levels; other zlib levels go to the standard library.
FAST_LEVELS = (1, 2, 3)

_scratch = threading.local()


def fast_compressor_available() -> bool:
    """True when ISA-L is installed (levels 1-3 take the fast path)."""
    return _isal_zlib is not None


def _chunk(kind: bytes, payload: bytes) -> bytes:
    return (struct.pack('>I', len(payload)) + kind + payload
            + struct.pack('>I', zlib.crc32(payload, zlib.crc32(kind))))


def _filtered_rows(rows: np.ndarray, bpp: int) -> np.ndarray:
    """Rows (H, W*bpp) uint8 -> (H, 1 + W*bpp) with the Sub filter byte first.

    The buffer is per thread and reused while the image size stays (encoder threads run
    concurrently, each with its own).
    """
    h, n = rows.shape
    out = getattr(_scratch, 'rows', None)
    if out is None or out.shape != (h, n + 1):
        out = np.empty((h, n + 1), np.uint8)
        _scratch.rows = out
    out[:, 0] = _FILTER_SUB
    out[:, 1:1 + bpp] = rows[:, :bpp]
    np.subtract(rows[:, bpp:], rows[:, :-bpp], out=out[:, 1 + bpp:])  # uint8 wraps mod 256
    return out


def _compress(data: memoryview, level: int) -> bytes:
    if _isal_zlib is not None and level in FAST_LEVELS:
        return _isal_zlib.compress(data, level)
    return zlib.compress(data, level)


def _encode(rows: np.ndarray, width: int, height: int, bit_depth: int, colour: int,
            bpp: int, level: int) -> bytes:
    if not 0 <= level <= 9:
        raise ValueError(f'PNG level {level} outside 0..9')
    filtered = _filtered_rows(rows, bpp)
    header = struct.pack('>IIBBBBB', width, height, bit_depth, colour, 0, 0, 0)
    idat = _compress(memoryview(filtered).cast('B'), level)
    return b''.join((PNG_SIGNATURE, _chunk(b'IHDR', header), _chunk(b'IDAT', idat),
                     _chunk(b'IEND', b'')))


def encode_rgb8(rgb: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of a uint8 HxWx3 RGB image (channel order as stored, no BGR swap)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f'encode_rgb8 needs uint8 HxWx3, got {rgb.dtype} {rgb.shape}')
    h, w = rgb.shape[:2]
    rows = np.ascontiguousarray(rgb).reshape(h, w * 3)
    return _encode(rows, w, h, 8, _RGB, 3, level)


def encode_grey16(image: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of a uint16 HxW image (PNG stores 16-bit samples big-endian)."""
    if image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError(f'encode_grey16 needs uint16 HxW, got {image.dtype} {image.shape}')
    h, w = image.shape
    rows = image.astype('>u2').view(np.uint8).reshape(h, w * 2)
    return _encode(rows, w, h, 16, _GREY, 2, level)


__all__ = ['encode_grey16', 'encode_rgb8', 'fast_compressor_available', 'FAST_LEVELS',
           'PNG_SIGNATURE']
