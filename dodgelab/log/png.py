"""A small, fast PNG writer for 16-bit single-channel images (depth in millimetres).

libpng (through OpenCV) spends most of a 640x480 depth frame in zlib's deflate; ISA-L's
deflate is about four times faster. Every row uses PNG's "Up" filter (the byte minus
the one above it), which suits smooth depth and costs one numpy subtraction. The
output is an ordinary PNG (any decoder reads the same pixels back).
"""

from __future__ import annotations

import struct

import numpy as np
from isal import isal_zlib

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: IHDR fields: width, height, bit depth, colour type, compression, filter, interlace
IHDR = struct.Struct(">IIBBBBB")
_UP = 2  # PNG filter type "Up"


def chunk_crc(kind: bytes, data: bytes) -> int:
    """A PNG chunk's CRC-32 over its type and data (PNG spec §5.3)."""
    return isal_zlib.crc32(data, isal_zlib.crc32(kind)) & 0xFFFFFFFF


def png16_size(data: bytes | memoryview) -> tuple[int, int] | None:
    """(width, height) of a PNG whose header says 16-bit grey, not interlaced (the
    signature, then an IHDR chunk with a matching CRC-32, PNG spec §11.2.2); None for
    anything else. Only the first 33 bytes are read: the pixels are not checked."""
    head = bytes(data[:33])
    if len(head) < 33 or head[:8] != PNG_SIGNATURE or head[8:16] != b"\x00\x00\x00\rIHDR":
        return None
    body = head[16:29]
    if chunk_crc(b"IHDR", body) != struct.unpack_from(">I", head, 29)[0]:
        return None
    w, h, depth, colour, comp, filt, interlace = IHDR.unpack(body)
    if depth != 16 or colour != 0 or comp or filt or interlace or w <= 0 or h <= 0:
        return None
    return int(w), int(h)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", chunk_crc(kind, data))


def encode_png16(img: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of ``img`` ((H, W) uint16, grey, 16 bit) deflated by ISA-L at ``level`` (0-3)."""
    if img.ndim != 2 or img.dtype != np.uint16 or img.size == 0:
        raise ValueError(f"encode_png16 needs a non-empty (H, W) uint16 array, got "
                         f"{img.dtype} {img.shape}")
    H, W = img.shape
    be = img.astype(">u2").view(np.uint8).reshape(H, 2 * W)  # PNG samples are big-endian
    rows = np.empty((H, 2 * W + 1), np.uint8)
    rows[:, 0] = _UP
    rows[0, 1:] = be[0]  # the row above the first is zeros
    np.subtract(be[1:], be[:-1], out=rows[1:, 1:])  # uint8 wraps modulo 256, as PNG's
    ihdr = IHDR.pack(W, H, 16, 0, 0, 0, 0)  # 16-bit grey, no interlace
    idat = isal_zlib.compress(rows, int(np.clip(level, 0, 3)))
    return PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
