"""CDR (ROS 2, little endian) encoding of the messages dodgelab writes, straight from arrays.

:class:`CdrWriter` lays out primitives, strings and sequences with the alignment rules
of the ROS 2 CDR encoding (each primitive aligned to its size, counted from the end of
the 4-byte encapsulation header; a string is a uint32 length including the NUL, the
bytes and the NUL; a sequence a uint32 count then its elements). The ``encode_*``
functions write the message types of ``outputs.mcap`` without building a message object
per field; ``tests/test_log_cdr.py`` checks each against rosbags' serializer of the
same message built by :class:`dodgelab.log.msgs.MsgFactory`, byte for byte.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

_HEAD = b"\x00\x01\x00\x00"  # CDR_LE encapsulation
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_TIME = struct.Struct("<iI")
_F64X3 = struct.Struct("<3d")
_F64X7 = struct.Struct("<7d")
_F32X4 = struct.Struct("<4f")
_ID_QUAT = (0.0, 0.0, 0.0, 1.0)


class CdrWriter:
    """An append-only CDR buffer (little endian)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_HEAD)

    def align(self, n: int) -> None:
        """Pad with zeros to a multiple of ``n`` bytes of payload."""
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += bytes(pad)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += _I32.pack(v)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def f64(self, v: float) -> None:
        self.align(8)
        self.buf += _F64.pack(v)

    def boolean(self, v: bool) -> None:
        self.buf.append(1 if v else 0)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b
        self.buf.append(0)

    def time(self, t_ns: int) -> None:
        """builtin_interfaces/Time (or Duration) of ``t_ns`` nanoseconds."""
        self.align(4)
        self.buf += _TIME.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)

    def header(self, t_ns: int, frame_id: str) -> None:
        """std_msgs/Header."""
        self.time(int(t_ns))
        self.string(frame_id)

    def f64_rows(self, a: np.ndarray) -> None:
        """A sequence of fixed float64 structs (Point: rows of 3) from an (n, k) array."""
        a = np.ascontiguousarray(a, dtype="<f8")
        self.u32(a.shape[0])
        if a.shape[0]:
            self.align(8)
            self.buf += a.tobytes()

    def octets(self, data: bytes | np.ndarray) -> None:
        """A uint8 (or bool) sequence."""
        b = bytes(data) if not isinstance(data, np.ndarray) else data.astype(np.uint8).tobytes()
        self.u32(len(b))
        self.buf += b

    def pose_stamped(self, t_ns: int, frame_id: str, p: Sequence[float],
                     q: Sequence[float] = _ID_QUAT) -> None:
        """geometry_msgs/PoseStamped as a field or a sequence element."""
        self.header(t_ns, frame_id)
        self.align(8)
        self.buf += _F64X7.pack(*p, *q)

    def bytes(self) -> bytes:
        """The encoded message."""
        return bytes(self.buf)


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64."""
    w = CdrWriter()
    w.f64(float(value))
    return w.bytes()


def encode_pose_stamped(t_ns: int, frame_id: str, p: np.ndarray,
                        q: Sequence[float] = _ID_QUAT) -> bytes:
    """geometry_msgs/PoseStamped."""
    w = CdrWriter()
    w.pose_stamped(t_ns, frame_id, np.asarray(p, float).reshape(3).tolist(),
                   tuple(float(x) for x in q))
    return w.bytes()


def encode_path(t_ns: int, positions: np.ndarray, stamps_ns: np.ndarray,
                frame_id: str = "world") -> bytes:
    """nav_msgs/Path of positions (identity orientation), as ``MsgFactory.path``."""
    w = CdrWriter()
    w.header(t_ns, frame_id)
    P = np.asarray(positions, float).reshape(-1, 3).tolist()
    S = [int(s) for s in stamps_ns]
    if len(S) != len(P):
        raise ValueError(f"{len(P)} positions but {len(S)} stamps")
    w.u32(len(P))
    for s, p in zip(S, P, strict=True):
        w.pose_stamped(s, frame_id, p)
    return w.bytes()


def encode_event(t_ns: int, name: str, detail: str = "", frame_id: str = "world") -> bytes:
    """dodgelab_msgs/Event."""
    w = CdrWriter()
    w.header(t_ns, frame_id)
    w.string(name)
    w.string(detail)
    return w.bytes()


def encode_joints3d(t_ns: int, persons: Sequence[tuple[int, np.ndarray, np.ndarray]],
                    frame_id: str = "world", layout: str = "coco17") -> bytes:
    """dodgelab_msgs/Joints3D; ``persons``: ``(track_id, joints (J, 3), valid (J,))``."""
    w = CdrWriter()
    w.header(t_ns, frame_id)
    w.string(layout)
    w.u32(len(persons))
    for tid, J, valid in persons:
        w.i32(int(tid))
        w.f64_rows(np.asarray(J, float).reshape(-1, 3))
        w.octets(np.asarray(valid, bool))
    return w.bytes()


def encode_candidates(t_ns: int, t0_ns: int, cands: Sequence[object],
                      ivory: Sequence[float], frame_id: str = "world") -> bytes:
    """dodgelab_msgs/Candidates (alpha, beta, gamma = ``ivory``), as ``MsgFactory.candidates``."""
    w = CdrWriter()
    w.header(t_ns, frame_id)
    for x in ivory:
        w.f64(float(x))
    w.u32(len(cands))
    for c in cands:
        w.time(int(t0_ns + round(c.t_release_s * 1e9)))  # type: ignore[attr-defined]
        w.i32(int(c.person_id))  # type: ignore[attr-defined]
        w.i32(int(c.joint))  # type: ignore[attr-defined]
        w.align(8)
        w.buf += _F64X3.pack(*np.asarray(c.p0, float).reshape(3).tolist())  # type: ignore[attr-defined]
        w.buf += _F64X3.pack(*np.asarray(c.v0, float).reshape(3).tolist())  # type: ignore[attr-defined]
        w.f64(float(c.survival_s))  # type: ignore[attr-defined]
    return w.bytes()


def _string_bytes(s: str) -> bytes:
    """A CDR string (uint32 length with the NUL, bytes, NUL), cached per text."""
    b = _STRINGS.get(s)
    if b is None:
        e = s.encode()
        b = _STRINGS[s] = _U32.pack(len(e) + 1) + e + b"\x00"
    return b


_STRINGS: dict[str, bytes] = {}
_ZEROS = tuple(bytes(k) for k in range(8))
_I32X3 = struct.Struct("<3i")
_POSE_SCALE_COLOR = struct.Struct("<10d4f")


def marker(w: CdrWriter, t_ns: int, ns: str, mid: int, mtype: int, *, action: int = 0,
           points: np.ndarray | None = None, position: np.ndarray | None = None,
           scale: Sequence[float] = (1.0, 1.0, 1.0),
           rgba: Sequence[float] = (1.0, 1.0, 1.0, 1.0), lifetime_ns: int = 0,
           frame_id: str = "world", text: str = "") -> None:
    """Append a visualization_msgs/Marker (the fields ``MsgFactory.marker`` sets).

    The layout of :class:`CdrWriter`, with the paddings worked out inline (a replay
    writes thousands of markers)."""
    buf = w.buf
    t_ns = int(t_ns)
    buf += _ZEROS[-(len(buf) - 4) % 4]
    buf += _TIME.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)  # header.stamp
    buf += _string_bytes(frame_id)
    buf += _ZEROS[-(len(buf) - 4) % 4]
    buf += _string_bytes(ns)
    buf += _ZEROS[-(len(buf) - 4) % 4]
    buf += _I32X3.pack(int(mid), int(mtype), int(action))
    x, y, z = (0.0, 0.0, 0.0) if position is None else \
        np.asarray(position, float).reshape(3).tolist()
    buf += _ZEROS[-(len(buf) - 4) % 8]
    buf += _POSE_SCALE_COLOR.pack(x, y, z, *_ID_QUAT, *(float(v) for v in scale),
                                  *(float(v) for v in rgba))  # pose, scale, color
    life = max(int(lifetime_ns), 0)
    buf += _TIME.pack(life // 1_000_000_000, life % 1_000_000_000)  # lifetime (Duration)
    buf.append(0)  # frame_locked
    if points is None:
        w.u32(0)
    else:
        w.f64_rows(np.asarray(points, float).reshape(-1, 3))
    key = ((len(buf) - 4) % 4, text)
    tail = _MARKER_TAILS.get(key)
    if tail is None:  # the fields after the points depend only on the offset mod 4
        t = CdrWriter()
        t.buf += bytes(key[0])
        t.u32(0)  # colors
        t.string("")  # texture_resource
        t.header(0, "")  # texture: CompressedImage with an empty header, format and data
        t.string("")
        t.u32(0)
        t.u32(0)  # uv_coordinates
        t.string(text)
        t.string("")  # mesh_resource
        t.string("")  # mesh_file.filename
        t.u32(0)  # mesh_file.data
        t.boolean(False)  # mesh_use_embedded_materials
        tail = _MARKER_TAILS[key] = bytes(t.buf[4 + key[0]:])
    buf += tail


_MARKER_TAILS: dict[tuple[int, str], bytes] = {}


class MarkerArrayWriter:
    """visualization_msgs/MarkerArray built marker by marker (count patched at the end)."""

    def __init__(self) -> None:
        self.w = CdrWriter()
        self.w.u32(0)
        self.n = 0

    def add(self, t_ns: int, ns: str, mid: int, mtype: int, **kw: object) -> None:
        """Append one marker (arguments of :func:`marker`)."""
        marker(self.w, t_ns, ns, mid, mtype, **kw)  # type: ignore[arg-type]
        self.n += 1

    def bytes(self) -> bytes:
        """The encoded MarkerArray."""
        _U32.pack_into(self.w.buf, 4, self.n)
        return self.w.bytes()
