"""formats/png.py: the hand-written PNG container decodes to the same pixels in two readers."""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
import subprocess
import sys

import cv2
import numpy as np
from PIL import Image
import pytest

from vslam_weather_ros.formats import png


def _scene_like(h: int = 120, w: int = 160) -> np.ndarray:
    """Smooth gradients + noise + flat areas: what filters and deflate see in renders."""
    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([x * 255 // w, y * 255 // h, (x + y) % 256], axis=-1).astype(np.uint8)
    img[h // 2:] = rng.integers(0, 256, (h - h // 2, w, 3), dtype=np.uint8)
    img[:10, :20] = 200
    return img


@pytest.mark.parametrize('level', [0, 1, 2, 3, 6, 9])
def test_rgb_round_trip_in_opencv_and_pillow(level: int) -> None:
    rgb = _scene_like()
    data = png.encode_rgb8(rgb, level)
    assert data.startswith(png.PNG_SIGNATURE)
    back_cv = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR_RGB)
    np.testing.assert_array_equal(back_cv, rgb)
    with Image.open(io.BytesIO(data)) as im:
        im.load()  # Pillow verifies every chunk CRC and the zlib stream
        assert im.mode == 'RGB'
        np.testing.assert_array_equal(np.asarray(im), rgb)


def test_grey16_round_trip_keeps_all_bits() -> None:
    rng = np.random.default_rng(3)
    depth = rng.integers(0, 65536, (60, 80), dtype=np.uint16)
    depth[:5] = 65535
    depth[5:10] = 0
    data = png.encode_grey16(depth, 1)
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, depth)
    with Image.open(io.BytesIO(data)) as im:
        np.testing.assert_array_equal(np.asarray(im).astype(np.uint16), depth)


def test_bytes_are_deterministic_and_views_accepted() -> None:
    big = np.zeros((120, 320, 3), np.uint8)
    big[:, :160] = _scene_like()
    view = big[:, :160]  # not contiguous: the encoder must not read past the view
    assert png.encode_rgb8(view) == png.encode_rgb8(np.ascontiguousarray(view))
    assert png.encode_rgb8(view) == png.encode_rgb8(_scene_like())


def test_compresses_real_content() -> None:
    rgb = _scene_like()
    assert len(png.encode_rgb8(rgb, 1)) < 0.75 * rgb.nbytes
    assert len(png.encode_rgb8(rgb, 0)) > rgb.nbytes  # stored: the raw rows plus framing


@pytest.mark.parametrize('bad', [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32),
                                 np.zeros((4, 4, 4), np.uint8)])
def test_rejects_wrong_arrays(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match='uint8 HxWx3'):
        png.encode_rgb8(bad)


def test_rejects_bad_level() -> None:
    with pytest.raises(ValueError, match='outside 0..9'):
        png.encode_rgb8(_scene_like(), 10)


def test_without_libdeflate_the_standard_zlib_gives_a_valid_png(
        monkeypatch: pytest.MonkeyPatch) -> None:
    rgb = _scene_like()
    fast = png.encode_rgb8(rgb, 1)
    monkeypatch.setattr(png, '_libdeflate', None)
    assert png.compressor().startswith('zlib ')
    slow = png.encode_rgb8(rgb, 1)
    back = cv2.imdecode(np.frombuffer(slow, np.uint8), cv2.IMREAD_COLOR_RGB)
    np.testing.assert_array_equal(back, rgb)
    assert slow[:33] == fast[:33]  # same signature and header; only the deflate stream differs


def _digests() -> list[str]:
    """sha256 of two images (one 5x5 tiles of the other) at levels 1 and 6."""
    big = np.tile(_scene_like(), (5, 5, 1))
    return [hashlib.sha256(png.encode_rgb8(img, level)).hexdigest()
            for img in (_scene_like(), big) for level in (1, 6)]


_DIGESTS_IN_A_FRESH_PROCESS = """
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test.test_png_encode import _digests
junk = [bytes(np.random.default_rng(i).integers(0, 256, 300_000, np.uint8)) for i in range(8)]
del junk  # freed, so the encoder's buffers come from memory full of other bytes
print(' '.join(_digests()))
"""


def test_bytes_are_the_same_in_other_processes_and_heaps() -> None:
    # Why: ISA-L once wrote two different streams for the same pixels in two camera processes
    # (CI, 2026-12-20); the PNG bytes must depend on the pixels and the level only.
    here = _digests()
    root = str(Path(__file__).resolve().parents[1])
    base = {k: v for k, v in os.environ.items() if k != 'MALLOC_PERTURB_'}
    for perturb in ({}, {'MALLOC_PERTURB_': '165'}):  # glibc fills malloc'd/freed memory
        env = {**base, **perturb, 'MALLOC_MMAP_THRESHOLD_': '4000000000'}
        out = subprocess.run([sys.executable, '-c', _DIGESTS_IN_A_FRESH_PROCESS, root], env=env,
                             capture_output=True, text=True, timeout=120, check=True)
        assert out.stdout.split() == here, f'environment {perturb}'


#: sha256 of the test images below as written with deflate 0.9.0 (requirements-core.txt).
_PINNED = {'libdeflate (deflate 0.9.0)':
           'a7668cbc158e6a429baf57d8727af4b353fdc4522eca9b4a51828b9f568cd448'}


def test_bytes_match_those_of_the_pinned_compressor_on_any_machine() -> None:
    # The same on every CPU (libdeflate has no per-CPU compressor kernels), so a sequence
    # written here and in CI, or by two users, has the same PNG bytes where its pixels agree.
    if png.compressor() not in _PINNED:
        pytest.skip(f'no pinned digest for {png.compressor()} (requirements-core.txt pins '
                    f'{next(iter(_PINNED))}): bytes differ by compressor version')
    big = np.tile(_scene_like(), (5, 5, 1))
    depth = np.arange(60 * 80, dtype=np.uint16).reshape(60, 80) * 13
    data = png.encode_rgb8(big, 1) + png.encode_grey16(depth, 1)
    assert hashlib.sha256(data).hexdigest() == _PINNED[png.compressor()]
