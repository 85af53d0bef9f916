"""A fast decoder for the PNGs of ``compressedDepth``: 16-bit grey, not interlaced.

libpng (through ``cv2.imdecode``) spends ~2.5 ms on a 640x480 depth frame, most of it in
zlib's inflate; ISA-L inflates the same stream about three times faster, and PNG's row
filters (None, Sub, Up, Average, Paeth; PNG spec §9) are undone by one compiled loop.
PNG is lossless, so the pixels are exactly libpng's. Anything else (other bit depths or
colour types, interlacing, a bad chunk CRC, a stream that does not inflate to the image
size, an unknown filter type) returns ``None`` and the caller uses libpng, which then
decides what the data is — so damaged input behaves exactly as before.
"""

from __future__ import annotations

import struct

import numpy as np
from isal import isal_zlib
from numba import njit

from dodgelab.log.png import IHDR, PNG_SIGNATURE, chunk_crc


@njit(cache=True, nogil=True)
def _paeth(a: int, b: int, c: int) -> int:  # pragma: no cover - compiled
    """PNG's Paeth predictor (spec §9.4): of a, b, c the one nearest to a + b - c."""
    pa = abs(b - c)
    pb = abs(a - c)
    pc = abs(a + b - 2 * c)
    if pa <= pb and pa <= pc:
        return a
    if pb <= pc:
        return b
    return c


@njit(cache=True, nogil=True)
def _unfilter2(raw: np.ndarray, h: int, stride: int) -> np.ndarray:  # pragma: no cover
    """Undo the per-row filters of ``raw`` (h rows of 1 + stride bytes, 2 bytes a pixel);
    (h, stride) uint8, or an empty array when a row has an unknown filter type. The row
    above the first and the bytes left of each row's first pixel are zeros (PNG spec
    §9.2); ``a`` (left) and ``c`` (upper left) ride in registers, one pair per byte lane."""
    out = np.empty((h + 1) * stride, np.uint8)
    out[:stride] = 0  # the zero row above the image
    for r in range(h):
        ft = raw[r * (stride + 1)]
        src = r * (stride + 1) + 1
        cur = (r + 1) * stride
        up = r * stride
        a0 = a1 = c0 = c1 = np.int32(0)
        if ft == 0:  # None
            for i in range(stride):
                out[cur + i] = raw[src + i]
        elif ft == 1:  # Sub: x + a (uint8 sums wrap modulo 256, as PNG's)
            s8 = raw[src:src + stride]
            o8 = out[cur:cur + stride]
            u0 = u1 = np.uint8(0)
            for i in range(0, stride, 2):
                u0 = np.uint8(u0 + s8[i])
                u1 = np.uint8(u1 + s8[i + 1])
                o8[i] = u0
                o8[i + 1] = u1
        elif ft == 2:  # Up: x + b
            for i in range(stride):
                out[cur + i] = raw[src + i] + out[up + i]
        elif ft == 3:  # Average: x + floor((a + b) / 2)
            for i in range(0, stride, 2):
                a0 = (np.int32(raw[src + i]) + ((a0 + np.int32(out[up + i])) >> 1)) & 0xFF
                a1 = (np.int32(raw[src + i + 1])
                      + ((a1 + np.int32(out[up + i + 1])) >> 1)) & 0xFF
                out[cur + i] = a0
                out[cur + i + 1] = a1
        elif ft == 4:  # Paeth
            for i in range(0, stride, 2):
                b0 = np.int32(out[up + i])
                b1 = np.int32(out[up + i + 1])
                a0 = (np.int32(raw[src + i]) + _paeth(a0, b0, c0)) & 0xFF
                a1 = (np.int32(raw[src + i + 1]) + _paeth(a1, b1, c1)) & 0xFF
                out[cur + i] = a0
                out[cur + i + 1] = a1
                c0, c1 = b0, b1
        else:
            return np.empty((0, 0), np.uint8)
    return out[stride:].reshape(h, stride)


def decode_png16(data: bytes | memoryview | np.ndarray) -> np.ndarray | None:
    """(H, W) uint16 pixels of a 16-bit grey, non-interlaced PNG; ``None`` for anything
    else or anything inconsistent (the caller then falls back to libpng)."""
    b = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    if b[:8] != PNG_SIGNATURE:
        return None
    off, n = 8, len(b)
    ihdr = None
    idat: list[bytes] = []
    while off + 12 <= n:
        length, kind = struct.unpack_from(">I4s", b, off)
        end = off + 12 + length
        if end > n:
            return None
        body = b[off + 8:off + 8 + length]
        critical = not (kind[0] & 0x20)
        if critical and chunk_crc(kind, body) != struct.unpack_from(">I", b, end - 4)[0]:
            return None
        if kind == b"IHDR":
            if length != 13:
                return None
            ihdr = IHDR.unpack(body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        elif critical:  # PLTE or an unknown critical chunk: not a grey image for us
            return None
        off = end
    else:
        return None  # no IEND
    if ihdr is None or not idat:
        return None
    w, h, depth, colour, comp, filt, interlace = ihdr
    if depth != 16 or colour != 0 or comp or filt or interlace or w <= 0 or h <= 0:
        return None
    stride = 2 * w
    try:
        raw = isal_zlib.decompress(b"".join(idat))
    except Exception:  # noqa: BLE001 - libpng decides what a broken stream is
        return None
    if len(raw) != h * (stride + 1):
        return None
    rows = _unfilter2(np.frombuffer(raw, np.uint8), h, stride)
    if rows.shape[0] != h:
        return None
    return rows.view(">u2").reshape(h, w).astype(np.uint16)
