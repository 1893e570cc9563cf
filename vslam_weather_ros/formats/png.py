"""Fast, deterministic PNG encoding for the sequence writers (RGB8 and 16-bit grey).

Why not ``cv2.imencode``: at 800x600 libpng + zlib level 1 costs 16-23 ms per RGB image on this
CPU, as much as rendering the camera, so generation was bound by PNG encoding.  A PNG is a
small container around a zlib stream of filtered rows; this module writes the container itself
and filters in numpy (PNG filter *Sub* on every row, ~0.2 ms: one vectorised subtraction), and
compresses with libdeflate (``deflate``) at the writer's level (1 by default: ~2x faster than
zlib level 1 and ~10 % smaller on terrain frames, ``docs/simulation.md``).  Every reader
(OpenCV, libpng, Pillow, rosbags tools) decodes the result.

Why libdeflate and not Intel ISA-L, 2-3x faster again: the bytes must be a pure function of
(pixels, level, compressor version), or "same id and seed, same files" fails.  With ISA-L
(python-isal 1.9.1, level 1) CI once wrote two different IDATs for the same pixels (same
Adler-32) in two runs of one test; ISA-L's compressor has had reads of uninitialised state
(intel/isa-l#295) and dispatches to per-CPU kernels.  libdeflate's compressor is deterministic
for a given version (ebiggers/libdeflate#400).  Without ``deflate`` the standard library's zlib
is used: valid, deterministic, other bytes, ~2x slower.
"""

from __future__ import annotations

import struct
import threading
import zlib

import numpy as np

try:  # pinned in requirements-core.txt; the standard zlib without it (other bytes, slower)
    import deflate as _libdeflate
except ImportError:  # pragma: no cover - exercised only on machines without deflate
    _libdeflate = None

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
#: PNG colour types used here: 0 = greyscale, 2 = truecolour (RGB).
_GREY, _RGB = 0, 2
#: PNG row filter type 1 (Sub): each byte minus the byte one pixel to its left, mod 256.
_FILTER_SUB = 1

_scratch = threading.local()


def compressor() -> str:
    """Which deflate writes the IDATs, with its version: the bytes depend on it (provenance)."""
    if _libdeflate is not None:
        return f'libdeflate (deflate {_libdeflate.__version__})'
    return f'zlib {zlib.ZLIB_RUNTIME_VERSION}'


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
    if _libdeflate is not None:
        return _libdeflate.zlib_compress(data, level)  # GIL released: encoder threads scale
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


__all__ = ['compressor', 'encode_grey16', 'encode_rgb8', 'PNG_SIGNATURE']
