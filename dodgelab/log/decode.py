"""Decode ROS messages (rosbags dataclasses) to numpy.

Every function takes a deserialised message and returns arrays in dodgelab's units:
colour as (H, W, 3) uint8 **RGB**, depth as (H, W) float32 **metres** (0 = invalid),
poses as position (3,) + quaternion xyzw (4,). Unknown encodings and data
inconsistent with the header raise :class:`~dodgelab.errors.EncodingError`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from dodgelab.errors import EncodingError
from dodgelab.log.png import PNG_SIGNATURE, png16_size
from dodgelab.types import CameraModel, Keypoints2D, Person2D

#: encoding -> (numpy dtype char, channels)
_IMAGE_ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3), "bgr8": ("u1", 3), "rgba8": ("u1", 4), "bgra8": ("u1", 4),
    "mono8": ("u1", 1), "8UC1": ("u1", 1), "8UC3": ("u1", 3),
    "mono16": ("u2", 1), "16UC1": ("u2", 1), "32FC1": ("f4", 1),
}


@dataclass(frozen=True)
class PoseSample:
    """A geometry_msgs/PoseStamped read straight from its CDR bytes (:func:`pose_stamped_cdr`):
    header stamp (ns, as :func:`stamp_ns`), position and quaternion (xyzw)."""

    t_ns: int
    p: np.ndarray
    q: np.ndarray


_POSE_HEAD = struct.Struct("<iII")
_POSE_BODY = struct.Struct("<7d")


def pose_stamped_cdr(data: bytes | memoryview) -> PoseSample:
    """Parse a little-endian CDR geometry_msgs/PoseStamped (standard definition: header
    stamp, frame_id, position x y z, orientation x y z w); ``ValueError`` if it does not
    fit. The numbers are the float64 fields as stored (the same as rosbags' decoder)."""
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        raise ValueError("not a little-endian CDR PoseStamped")
    sec, nsec, n = _POSE_HEAD.unpack_from(data, 4)
    pos = 16 + n
    pos += -(pos - 4) % 8
    if n < 1 or pos + 56 > len(data):
        raise ValueError("PoseStamped shorter than its fields")
    v = _POSE_BODY.unpack_from(data, pos)
    return PoseSample(sec * 1_000_000_000 + nsec, np.array(v[:3]), np.array(v[3:]))


def stamp_ns(header: Any) -> int:
    """``header.stamp`` as integer nanoseconds."""
    s = header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def image_array(msg: Any, topic: str = "") -> np.ndarray:
    """sensor_msgs/Image -> array (H, W[, C]) honouring ``step`` and ``is_bigendian``."""
    enc = msg.encoding
    if enc not in _IMAGE_ENCODINGS:
        raise EncodingError(
            f"{topic or 'image'}: unknown image encoding {enc!r}; supported: "
            f"{', '.join(_IMAGE_ENCODINGS)}")
    kind, ch = _IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = int(kind[1])
    row_bytes = w * ch * itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < row_bytes or data.size < step * (h - 1) + row_bytes:
        raise EncodingError(
            f"{topic or 'image'}: {w}x{h} {enc} with step {step} needs "
            f"{step * h} bytes but the message has {data.size}; the image is inconsistent")
    dtype = np.dtype(("<" if kind[0] != "u" or itemsize > 1 else "|") + kind)
    if itemsize > 1 and msg.is_bigendian:
        dtype = dtype.newbyteorder(">")
    if data.size < step * h:  # last row unpadded
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    rows = data[: step * h].reshape(h, step)[:, :row_bytes]
    arr = np.ascontiguousarray(rows).view(dtype).reshape(h, w, ch) if ch > 1 else \
        np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    if dtype.byteorder == ">":
        arr = arr.astype(dtype.newbyteorder("="))
    return arr


def color_image(msg: Any, topic: str = "") -> np.ndarray:
    """Image or CompressedImage -> (H, W, 3) uint8 RGB."""
    if hasattr(msg, "format"):
        return _compressed_color(msg, topic)
    arr = image_array(msg, topic)
    enc = msg.encoding
    if enc in ("rgb8", "8UC3"):
        return arr
    if enc == "bgr8":
        return arr[..., ::-1].copy()
    if enc == "rgba8":
        return arr[..., :3].copy()
    if enc == "bgra8":
        return arr[..., 2::-1].copy()
    if enc in ("mono8", "8UC1"):
        return np.repeat(arr[..., None], 3, axis=2)
    raise EncodingError(f"{topic or 'colour'}: encoding {enc!r} is not a colour image encoding")


def encoded_color(msg: Any) -> tuple[str, bytes] | None:
    """``(media type, bytes)`` of a JPEG or PNG ``CompressedImage`` (by its magic bytes);
    None for a raw ``Image`` or anything else."""
    if not hasattr(msg, "format") or "compresseddepth" in (msg.format or "").lower():
        return None
    data = msg.data
    head = bytes(data[:8])
    if head[:3] == b"\xff\xd8\xff":
        return "image/jpeg", bytes(data)
    if head == PNG_SIGNATURE:
        return "image/png", bytes(data)
    return None


def _compressed_color(msg: Any, topic: str) -> np.ndarray:
    fmt = (msg.format or "").lower()
    buf = np.asarray(msg.data, dtype=np.uint8)
    if "compresseddepth" in fmt:
        raise EncodingError(f"{topic}: a compressedDepth image on a colour role")
    if not any(k in fmt for k in ("jpeg", "jpg", "png")) and fmt not in ("",):
        raise EncodingError(f"{topic}: unknown CompressedImage format {msg.format!r}; "
                            "supported: jpeg, png")
    import cv2  # only compressed images need it (kept off the start-up path)

    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)  # BGR
    if img is None:
        raise EncodingError(f"{topic}: CompressedImage ({msg.format}) data does not decode")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def depth_image(msg: Any, topic: str = "") -> np.ndarray:
    """Image (16UC1 mm / 32FC1 m) or compressedDepth -> (H, W) float32 metres, 0 = invalid."""
    if hasattr(msg, "format"):
        fmt = (msg.format or "").lower()
        buf = np.asarray(msg.data, dtype=np.uint8)
        if "compresseddepth" in fmt:
            return _compressed_depth(msg.format, buf, topic)
        if "png" in fmt:
            raw = png_pixels(buf)
        else:
            raise EncodingError(f"{topic}: depth CompressedImage format {msg.format!r} unknown; "
                                "supported: '16UC1; compressedDepth png', png")
        if raw is None or raw.ndim != 2:
            raise EncodingError(f"{topic}: compressed depth data does not decode to one channel")
        if raw.dtype == np.uint16:
            return raw.astype(np.float32) * np.float32(1e-3)
        if raw.dtype == np.float32:
            return np.nan_to_num(raw, nan=0.0, posinf=0.0, neginf=0.0)
        raise EncodingError(f"{topic}: compressed depth has dtype {raw.dtype}")
    arr = image_array(msg, topic)
    if msg.encoding in ("16UC1", "mono16"):  # RealSense: millimetres (one pass, float32)
        return np.multiply(arr, np.float32(1e-3), dtype=np.float32)
    if msg.encoding == "32FC1":
        out = np.nan_to_num(arr.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        out[out < 0] = 0.0
        return out
    raise EncodingError(f"{topic or 'depth'}: encoding {msg.encoding!r} is not a depth "
                        "encoding (16UC1 millimetres or 32FC1 metres)")


def png_pixels(buf: np.ndarray) -> np.ndarray | None:
    """PNG bytes -> pixels: 16-bit grey through :mod:`dodgelab.log.pngdecode` (the same
    pixels, ~2x faster), anything else (or anything it declines) through libpng."""
    from dodgelab.log.pngdecode import decode_png16

    raw = decode_png16(buf)
    if raw is not None:
        return raw
    import cv2  # only compressed images need it

    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


def depth_png(msg: Any) -> memoryview | None:
    """The PNG of a ``compressedDepth`` message whose pixels are millimetres (encoding
    ``16UC1``/``mono16``, PNG not RVL), its 12-byte header stripped, as a view of the
    message's bytes (no copy); None for any other depth (raw ``Image``, 32FC1 inverse
    depth, RVL, a payload whose PNG header is not 16-bit grey: :func:`png16_size`)."""
    fmt = getattr(msg, "format", None)
    if fmt is None or "compresseddepth" not in fmt.lower() or "rvl" in fmt.lower():
        return None
    if (fmt.split(";", 1)[0].strip() or "16UC1") not in ("16UC1", "mono16"):
        return None
    data = msg.data
    view = memoryview(data if isinstance(data, (bytes, bytearray, memoryview))
                      else np.asarray(data, dtype=np.uint8).reshape(-1)).cast("B")[12:]
    return view if png16_size(view) is not None else None


def _compressed_depth(fmt: str, buf: np.ndarray, topic: str) -> np.ndarray:
    """``compressed_depth_image_transport``'s format: a 12-byte header (int32 format,
    float32 depthParam[2]) then a 16-bit PNG. ``16UC1``: the PNG holds millimetres.
    ``32FC1``: it holds quantised inverse depth q = A / z + B (truncated; 0 = invalid),
    with A = depthParam[0], B = depthParam[1]; the depth is z = A / (q - B), in float32
    as the transport's decoder computes it."""
    enc = fmt.split(";", 1)[0].strip() or "16UC1"
    if "rvl" in fmt.lower():
        raise EncodingError(f"{topic}: compressedDepth 'rvl' is not supported; republish "
                            "with format png")
    if enc not in ("16UC1", "mono16", "32FC1"):
        raise EncodingError(f"{topic}: compressedDepth of encoding {enc!r} unknown; "
                            "supported: 16UC1 (mm), 32FC1 (inverse-depth quantised)")
    if len(buf) <= 12:
        raise EncodingError(f"{topic}: compressedDepth message shorter than its header")
    raw = png_pixels(buf[12:])  # after the 12-byte header
    if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
        raise EncodingError(f"{topic}: compressedDepth data does not decode to one 16-bit "
                            "channel")
    if enc != "32FC1":
        return np.multiply(raw, np.float32(1e-3), dtype=np.float32)
    a, b = np.frombuffer(buf[4:12].tobytes(), "<f4")
    if not (np.isfinite(a) and np.isfinite(b) and a > 0):
        raise EncodingError(f"{topic}: compressedDepth 32FC1 header has no usable "
                            f"quantisation parameters (A={a}, B={b})")
    with np.errstate(divide="ignore", invalid="ignore"):
        z = a / (raw.astype(np.float32) - b)
    z[(raw == 0) | ~np.isfinite(z) | (z < 0)] = 0.0
    return z.astype(np.float32, copy=False)


def camera_info(msg: Any) -> CameraModel:
    """sensor_msgs/CameraInfo -> :class:`CameraModel` (ROS 1 ``K``/``D`` accepted too)."""
    k = getattr(msg, "k", None)
    if k is None:
        k = msg.K
    d = getattr(msg, "d", None)
    if d is None:
        d = getattr(msg, "D", np.zeros(5))
    K = np.asarray(k, float)
    if K.size != 9:
        raise EncodingError(f"CameraInfo K has {K.size} values, not 9")
    K = K.reshape(3, 3).copy()
    D = np.asarray(d, float).copy()
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
        raise EncodingError("CameraInfo K or D is not finite (NaN/inf)")
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] > 0):
        raise EncodingError(f"CameraInfo K has no focal length (fx={K[0, 0]}, fy={K[1, 1]}, "
                            f"K[2,2]={K[2, 2]}): an uncalibrated camera")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise EncodingError(f"CameraInfo size {msg.width}x{msg.height} is empty")
    return CameraModel(width=int(msg.width), height=int(msg.height), K=K, D=D,
                       distortion_model=str(msg.distortion_model or "plumb_bob"),
                       frame_id=str(msg.header.frame_id))


def finite_pose(p: np.ndarray, q: np.ndarray) -> bool:
    """A usable pose sample: finite position and a finite, non-degenerate quaternion
    (mocap drivers publish NaN or a zero quaternion while a body is lost)."""
    ps = np.asarray(p, float).reshape(-1).tolist()
    qs = np.asarray(q, float).reshape(-1).tolist()
    return (all(math.isfinite(x) for x in ps) and all(math.isfinite(x) for x in qs)
            and sum(x * x for x in qs) > 1e-6)


def compressed_size(data: Any) -> tuple[int, int] | None:
    """``(height, width)`` of PNG or JPEG bytes from their header alone (None: unknown)."""
    b = bytes(data[:65536]) if not isinstance(data, bytes) else data[:65536]
    if b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) >= 24 and b[12:16] == b"IHDR":
        w, h = int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")
        return h, w
    if b[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(b):
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg = int.from_bytes(b[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # SOFn
            return int.from_bytes(b[i + 5:i + 7], "big"), int.from_bytes(b[i + 7:i + 9], "big")
        i += 2 + seg
    return None


def _pq(pose: Any) -> tuple[np.ndarray, np.ndarray]:
    p, o = pose.position, pose.orientation
    return (np.array([p.x, p.y, p.z], float), np.array([o.x, o.y, o.z, o.w], float))


def pose(msg: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """PoseStamped / Odometry / TransformStamped / PointStamped -> (stamp_ns, p, q_xyzw)."""
    t = stamp_ns(msg.header)
    if hasattr(msg, "transform"):
        tr = msg.transform
        return t, np.array([tr.translation.x, tr.translation.y, tr.translation.z]), \
            np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w])
    if hasattr(msg, "point"):
        pt = msg.point
        return t, np.array([pt.x, pt.y, pt.z], float), np.array([0.0, 0.0, 0.0, 1.0])
    pose_ = msg.pose
    if hasattr(pose_, "pose"):  # Odometry / PoseWithCovariance
        pose_ = pose_.pose
    p, q = _pq(pose_)
    return t, p, q


def rigid_bodies(msg: Any) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """mocap4r2_msgs/RigidBodies -> [(name, p, q)] (field names differ across versions)."""
    out = []
    for rb in msg.rigidbodies:
        name = getattr(rb, "rigid_body_name", None) or getattr(rb, "name", "")
        p, q = _pq(rb.pose)
        out.append((str(name), p, q))
    return out


def keypoints2d(msg: Any) -> Keypoints2D:
    """dodgelab_msgs/Keypoints2D -> :class:`Keypoints2D`."""
    persons = []
    for p in msg.persons:
        u = np.asarray(p.u, float)
        v = np.asarray(p.v, float)
        s = np.asarray(p.score, float)
        if not (u.shape == v.shape == s.shape):
            raise EncodingError("keypoints message with u/v/score of different lengths")
        persons.append(Person2D(track_id=int(p.track_id), uv=np.stack([u, v], axis=1), score=s))
    return Keypoints2D(stamp_ns=stamp_ns(msg.header), persons=persons,
                       latency_ms=float(msg.inference_ms))
