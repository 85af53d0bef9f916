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
