"""The ISA-L PNG decoder of compressedDepth against libpng (OpenCV) and a plain filter
written here from the PNG spec (§9): every filter type, mixed rows, several IDATs, and
everything it must hand back to libpng."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from dodgelab.errors import EncodingError
from dodgelab.log import decode
from dodgelab.log.png import encode_png16
from dodgelab.log.pngdecode import decode_png16


def _chunk(kind: bytes, body: bytes) -> bytes:
    return (struct.pack(">I", len(body)) + kind + body
            + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def _filter_row(ft: int, row: list[int], prev: list[int], bpp: int = 2) -> list[int]:
    """PNG's forward filter of one row of bytes (spec §9.2), in plain Python."""
    out = []
    for i, x in enumerate(row):
        a = row[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        pred = {0: 0, 1: a, 2: b, 3: (a + b) // 2, 4: _paeth(a, b, c)}.get(ft, 0)
        out.append((x - pred) % 256)
    return out


def _png(img: np.ndarray, filters: list[int], idat_parts: int = 1, interlace: int = 0,
         depth: int = 16) -> bytes:
    """A 16-bit grey PNG of ``img`` with row r filtered by ``filters[r % len(filters)]``."""
    h, w = img.shape
    be = img.astype(">u2").tobytes()
    stride = 2 * w
    prev = [0] * stride
    raw = bytearray()
    for r in range(h):
        row = list(be[r * stride:(r + 1) * stride])
        ft = filters[r % len(filters)]
        raw.append(ft)
        raw += bytes(_filter_row(ft, row, prev))
        prev = row
    z = zlib.compress(bytes(raw), 6)
    cut = np.linspace(0, len(z), idat_parts + 1).astype(int)
    idats = b"".join(_chunk(b"IDAT", z[cut[k]:cut[k + 1]]) for k in range(idat_parts))
    ihdr = struct.pack(">IIBBBBB", w, h, depth, 0, 0, 0, interlace)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"tEXt", b"k\x00v")
            + idats + _chunk(b"IEND", b""))


def _libpng(png: bytes) -> np.ndarray | None:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)


def _images() -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:48, 0:64]
    smooth = (900 + 40 * yy + 7 * xx).astype(np.uint16)
    smooth[10:20, 5:30] = 0
    return [rng.integers(0, 65536, (17, 13), dtype=np.uint16), smooth,
            np.full((1, 1), 65535, np.uint16), rng.integers(0, 65536, (1, 9), dtype=np.uint16),
            rng.integers(0, 65536, (9, 1), dtype=np.uint16)]


@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [4, 1, 3, 0, 2], [2, 4, 4, 3]])
def test_every_filter_type_gives_the_pixels(filters: list[int]) -> None:
    for img in _images():
        png = _png(img, filters, idat_parts=1 + img.shape[0] % 3)
        ref = _libpng(png)
        assert ref is not None and np.array_equal(ref, img)  # the test's encoder is right
        got = decode_png16(png)
        assert got is not None and got.dtype == np.uint16 and got.shape == img.shape
        assert np.array_equal(got, img)


@pytest.mark.parametrize("level", [0, 1, 3, 6, 9])
def test_libpng_encoded_depth_decodes_as_libpng(level: int) -> None:
    """OpenCV's encoder picks the row filters itself (adaptive): the same pixels back."""
    rng = np.random.default_rng(level)
    yy, xx = np.mgrid[0:120, 0:160]
    img = (1500 + 3000 / (1 + 0.02 * yy + 0.01 * xx)
           + rng.normal(0, 4, yy.shape)).astype(np.uint16)
    img[30:60, 40:90] = 0
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, level])
    assert ok
    got = decode_png16(buf.tobytes())
    assert got is not None and np.array_equal(got, _libpng(buf.tobytes()))
    got_arr = decode_png16(buf)  # a numpy buffer, as a message's data comes
    assert got_arr is not None and np.array_equal(got_arr, img)


def test_isal_writer_roundtrip() -> None:
    for img in _images():
        assert np.array_equal(decode_png16(encode_png16(img, 1)), img)


def test_what_it_hands_back_to_libpng() -> None:
    img = np.arange(6 * 5, dtype=np.uint16).reshape(6, 5) * 997
    good = _png(img, [1, 2])
    assert decode_png16(good) is not None
    bad_crc = bytearray(good)
    bad_crc[good.index(b"IDAT") + 6] ^= 0xFF  # a byte of the deflate stream
    ok8, png8 = cv2.imencode(".png", (img % 256).astype(np.uint8))
    assert ok8
    rgb16 = cv2.imencode(".png", np.dstack([img] * 3))[1].tobytes()
    for data in (bytes(bad_crc), png8.tobytes(), rgb16, _png(img, [1], interlace=1),
                 _png(img, [5]), good[:-12], good[:40], b"not a png at all", b""):
        assert decode_png16(data) is None


def test_depth_image_falls_back_to_libpng_on_its_errors() -> None:
    """A compressedDepth message the fast path declines is decided by libpng as before."""
    img = (np.arange(12, dtype=np.uint16).reshape(3, 4) + 1) * 1000

    class Msg:
        format = "16UC1; compressedDepth png"

        def __init__(self, data: bytes) -> None:
            self.data = np.frombuffer(data, np.uint8)

    head = struct.pack("<iff", 0, 0.0, 0.0)
    out = decode.depth_image(Msg(head + _png(img, [4, 3])))
    assert out.dtype == np.float32 and np.array_equal(out, img.astype(np.float32) * 1e-3)
    ok, png8 = cv2.imencode(".png", img.astype(np.uint8))
    with pytest.raises(EncodingError, match="16-bit"):
        decode.depth_image(Msg(head + png8.tobytes()))
    with pytest.raises(EncodingError, match="16-bit"):
        decode.depth_image(Msg(head + b"\x89PNG\r\n\x1a\n garbage"))

