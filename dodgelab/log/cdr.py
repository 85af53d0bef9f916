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
    poses = pose_records(len(w.buf) - 4, S, np.asarray(positions, float).reshape(-1, 3),
                         frame_id)
    if poses is not None:
        w.buf += poses.tobytes()
        return w.bytes()
    for s, p in zip(S, P, strict=True):
        w.pose_stamped(s, frame_id, p)
    return w.bytes()


def _tile(template: bytes, n: int) -> np.ndarray:
    return np.tile(np.frombuffer(template, np.uint8), (n, 1))


def _put(rows: np.ndarray, off: int, values: np.ndarray, dtype: str) -> None:
    """Write ``values`` (n, k) as ``dtype`` little-endian into bytes [off, off + k*size)."""
    v = np.ascontiguousarray(np.asarray(values).reshape(rows.shape[0], -1), dtype=dtype)
    rows[:, off:off + v.shape[1] * v.itemsize] = v.view(np.uint8)


def _times(stamps_ns: Sequence[int]) -> tuple[np.ndarray, np.ndarray] | None:
    """(sec, nanosec) of integer-ns stamps as ``CdrWriter.time`` packs them; None when one
    does not fit its int32 (the writer's own loop then raises as it always did)."""
    t = [int(x) for x in stamps_ns]
    sec = [x // 1_000_000_000 for x in t]
    if any(not -2**31 <= x < 2**31 for x in sec):
        return None
    return np.asarray(sec, "<i4"), np.asarray([x % 1_000_000_000 for x in t], "<u4")


def pose_records(offset: int, stamps_ns: Sequence[int], positions: np.ndarray,
                 frame_id: str, q: Sequence[float] = _ID_QUAT) -> np.ndarray | None:
    """PoseStamped elements (one row of bytes each) as :meth:`CdrWriter.pose_stamped`
    lays them out one after another from payload ``offset``, written column by column.

    The layout repeats when an element's size is a multiple of 8 (the largest
    alignment); otherwise (or for a stamp out of range) None, and the caller loops."""
    n = len(stamps_ns)
    if n == 0:
        return np.zeros((0, 0), np.uint8)
    t_off = -offset % 4  # header.stamp
    s_end = t_off + 8 + len(_string_bytes(frame_id))
    d_off = s_end + (-(offset + s_end) % 8)  # position, orientation
    size = d_off + 56
    times = _times(stamps_ns)
    if size % 8 or times is None or positions.shape != (n, 3):
        return None
    probe = CdrWriter()
    probe.buf += bytes(offset % 8)
    probe.pose_stamped(0, frame_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    rows = _tile(bytes(probe.buf[4 + offset % 8:]), n)
    assert rows.shape[1] == size, "pose layout"
    _put(rows, t_off, times[0], "<i4")
    _put(rows, t_off + 4, times[1], "<u4")
    _put(rows, d_off, positions, "<f8")
    _put(rows, d_off + 24, np.tile(np.asarray(q, float).reshape(1, 4), (n, 1)), "<f8")
    return rows


def encode_pose_stamped_many(stamps_ns: Sequence[int], positions: np.ndarray,
                             frame_id: str = "world",
                             q: Sequence[float] = _ID_QUAT) -> list[bytes]:
    """One geometry_msgs/PoseStamped message per row (as :func:`encode_pose_stamped`)."""
    P = np.asarray(positions, float).reshape(-1, 3)
    rows = pose_records(0, stamps_ns, P, frame_id, q)
    if rows is None:
        return [encode_pose_stamped(int(t), frame_id, p, q) for t, p in zip(
            stamps_ns, P, strict=True)]
    return [_HEAD + r for r in map(bytes, rows)]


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

    def add_points(self, t_ns: int, ns: str, ids: Sequence[int], mtype: int,
                   positions: np.ndarray, scales: np.ndarray, *,
                   rgba: Sequence[float] = (1.0, 1.0, 1.0, 1.0), lifetime_ns: int = 0,
                   frame_id: str = "world") -> None:
        """Append one marker per row of ``positions`` (n, 3) with ``scales`` (n, 3): the
        same bytes as :meth:`add` marker by marker (``points`` None, no text), written
        column by column when the layout repeats."""
        P = np.asarray(positions, float).reshape(-1, 3)
        S = np.asarray(scales, float).reshape(-1, 3)
        ids = [int(i) for i in ids]
        n = len(ids)
        if not n:
            return
        w = self.w
        off = len(w.buf) - 4
        probe = CdrWriter()
        probe.buf += bytes(off % 8)
        marker(probe, t_ns, ns, 0, mtype, position=(0.0, 0.0, 0.0), scale=(0.0, 0.0, 0.0),
               rgba=rgba, lifetime_ns=lifetime_ns, frame_id=frame_id)
        one = bytes(probe.buf[4 + off % 8:])
        # the fields' offsets within the marker (as marker() lays them out)
        o = -off % 4 + 8 + len(_string_bytes(frame_id))
        o += -(off + o) % 4 + len(_string_bytes(ns))
        id_off = o + -(off + o) % 4
        pose_off = id_off + 12 + (-(off + id_off + 12) % 8)
        if len(one) % 8 or P.shape != (n, 3) or S.shape != (n, 3) or \
                not all(-2**31 <= i < 2**31 for i in ids):
            for i, p, sc in zip(ids, P, S.tolist(), strict=True):
                self.add(t_ns, ns, i, mtype, position=p, scale=sc, rgba=rgba,
                         lifetime_ns=lifetime_ns, frame_id=frame_id)
            return
        rows = _tile(one, n)
        _put(rows, id_off, np.asarray(ids), "<i4")
        _put(rows, pose_off, P, "<f8")
        _put(rows, pose_off + 56, S, "<f8")
        w.buf += rows.tobytes()
        self.n += n

    def bytes(self) -> bytes:
        """The encoded MarkerArray."""
        _U32.pack_into(self.w.buf, 4, self.n)
        return self.w.bytes()
