"""Build small recordings in every supported container and encoding, for the tests.

The content is simple and exactly known: a UAV moving along x at 1 m/s, a camera
mounted on it, colour frames whose pixel (0, 0) encodes the frame index, depth
frames of constant known depth, 2D keypoints, wrist and ball mocap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from dodgelab.log.msgs import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    KEYPOINTS_2D,
    POSE_STAMPED,
    TF_MESSAGE,
    MsgFactory,
)
from dodgelab.log.typestore import base_typestore
from dodgelab.log.writer import McapBagWriter
from dodgelab.types import CameraModel, Keypoints2D, Person2D

T0 = 1_700_000_000_000_000_000
W, H = 64, 48
K = np.array([[50.0, 0, 32.0], [0, 50.0, 24.0], [0, 0, 1]])
CAM = CameraModel(W, H, K)
# camera looks along body +x: optical z = body x, optical x = -body y, optical y = -body z
R_UAV_CAM = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
P_UAV_CAM = np.array([0.1, 0.0, 0.05])


def q_uav_cam() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R_UAV_CAM).as_quat()


def uav_pos(t_ns: int) -> np.ndarray:
    t = (t_ns - T0) * 1e-9
    return np.array([t * 1.0, 0.0, 1.5])


def color_frame(i: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[..., 0] = 200
    img[..., 1] = 50
    img[..., 2] = 10
    img[0, 0] = (i % 256, 0, 0)
    return img


def depth_m(i: int) -> np.ndarray:
    d = np.full((H, W), 2.0 + 0.01 * i, np.float32)
    d[:, :4] = 0.0  # invalid band
    return d


def messages(n_frames: int = 10, rgb_encoding: str = "rgb8", depth_encoding: str = "16UC1",
             compressed: str | None = None, prefix: str = "/camera/camera",
             ts=None, mocap_lag_ns: int = 0, tf_split_ns: int | None = None,
             tf_static: bool = True, mocap_topic: str = "/vrpn_mocap/{}/pose",
             y_up: bool = False):
    """Yield (topic, msgtype, log_ns, msg) in log-time order.

    ``tf_static=False``: no /tf_static (the mount must come from the config).
    ``mocap_topic``: the mocap topic pattern, ``{}`` = the body name.
    ``y_up``: the mocap world is right-handed Y up (OptiTrack Motive's default): every
    pose is the same motion written in that world, via scipy (the reader's turn back is
    its own closed form). ``mocap_lag_ns``: the mocap clock runs behind the camera's by
    this much (a pose taken at true time t is stamped t - lag). ``tf_split_ns``: the
    mount comes as two tf_static messages, as a real rig publishes it — the camera driver's
    camera_link -> optical frame (rotation only) at the start and the UAV's
    uav -> camera_link (translation only) this much later, composing to the same mount.
    """
    f = MsgFactory(ts or base_typestore())
    out = []
    if not tf_static:
        pass
    elif tf_split_ns is None:
        tf = f.tf_message([f.transform_stamped(T0, "uav", "camera_color_optical_frame",
                                               P_UAV_CAM, q_uav_cam())])
        out.append(("/tf_static", TF_MESSAGE, T0, tf))
    else:
        out.append(("/tf_static", TF_MESSAGE, T0, f.tf_message([f.transform_stamped(
            T0, "camera_link", "camera_color_optical_frame", np.zeros(3), q_uav_cam())])))
        t1 = T0 + tf_split_ns
        out.append(("/tf_static", TF_MESSAGE, t1, f.tf_message([f.transform_stamped(
            t1, "uav", "camera_link", P_UAV_CAM, np.array([0, 0, 0, 1.0]))])))
    def world(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not y_up:
            return p, q
        from scipy.spatial.transform import Rotation
        # Z-up world -> Y-up world: the inverse of a +90 deg turn about x
        turn = Rotation.from_euler("x", 90, degrees=True).inv()
        return turn.apply(p), (turn * Rotation.from_quat(q)).as_quat()

    for k in range(0, n_frames * 4 + 8):  # mocap at 120 Hz
        t = T0 + k * 8_333_333
        out.append((mocap_topic.format("uav", "uav"), POSE_STAMPED, t,
                    f.pose_stamped(t - mocap_lag_ns, "world",
                                   *world(uav_pos(t), np.array([0, 0, 0, 1.0])))))
        out.append((mocap_topic.format("wrist", "wrist"), POSE_STAMPED, t,
                    f.pose_stamped(t, "world", *world(np.array([4.0, 0.3, 1.4]),
                                                      np.array([0, 0, 0, 1.0])))))
        out.append((mocap_topic.format("ball", "ball"), POSE_STAMPED, t,
                    f.pose_stamped(t, "world", *world(np.array([4.0, 0.3, 1.5]),
                                                      np.array([0, 0, 0, 1.0])))))
    for i in range(n_frames):
        t = T0 + 10_000_000 + i * 33_333_333
        rgb = color_frame(i)
        d = depth_m(i)
        if compressed:
            out.append((f"{prefix}/color/image_raw/compressed", COMPRESSED_IMAGE, t,
                        f.compressed_image(t, "camera_color_optical_frame", rgb, compressed)))
            out.append((f"{prefix}/aligned_depth_to_color/image_raw/compressedDepth",
                        COMPRESSED_IMAGE, t,
                        f.compressed_depth(t, "camera_color_optical_frame",
                                           np.round(d * 1000).astype(np.uint16))))
        else:
            arr = rgb[..., ::-1] if rgb_encoding == "bgr8" else rgb
            out.append((f"{prefix}/color/image_raw", IMAGE, t,
                        f.image(t, "camera_color_optical_frame", arr, rgb_encoding)))
            darr = np.round(d * 1000).astype(np.uint16) if depth_encoding == "16UC1" else d
            out.append((f"{prefix}/aligned_depth_to_color/image_raw", IMAGE, t,
                        f.image(t, "camera_color_optical_frame", darr, depth_encoding)))
        out.append((f"{prefix}/color/camera_info", CAMERA_INFO, t, f.camera_info(t, CAM)))
        uv = np.tile([[30.0, 20.0]], (17, 1)) + np.arange(17)[:, None]
        kp = Keypoints2D(t, [Person2D(0, uv, np.full(17, 0.9))], latency_ms=15.0)
        out.append(("/dodgelab/detector/keypoints", KEYPOINTS_2D, t + 15_000_000,
                    f.keypoints2d(kp)))
    out.sort(key=lambda x: x[2])
    return out


def write_mcap(path: Path, **kw) -> Path:
    with McapBagWriter(path) as w:
        for topic, ty, t, msg in messages(**kw):
            w.write(topic, ty, msg, t)
    return path


def write_rosbag2(path: Path, storage: str = "sqlite3", **kw) -> Path:
    ts = base_typestore()
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Ros2Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, ty, t, msg in messages(ts=ts, **kw):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=ts)
            w.write(conns[topic], t, bytes(ts.serialize_cdr(msg, ty)))
    return path


def _ros1_store():
    from rosbags.typesys import get_types_from_msg

    from dodgelab.log.typestore import dodgelab_msg_texts

    ts1 = get_typestore(Stores.ROS1_NOETIC)
    types = dict(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                    "tf2_msgs/msg/TFMessage"))
    for name, text in dodgelab_msg_texts().items():
        types.update(get_types_from_msg(text, name))
    ts1.register(types)
    return ts1


def _to_ros1(obj, ts1):
    """Copy a ROS 2 message object into the ROS 1 class of the same type (adds Header.seq)."""
    if isinstance(obj, list):
        return [_to_ros1(o, ts1) for o in obj]
    ty = getattr(obj, "__msgtype__", None)
    if ty is None:
        return obj
    cls = ts1.types[ty]
    kw = {}
    for name in cls.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        if ty == "std_msgs/msg/Header" and name == "seq":
            kw[name] = 0
            continue
        kw[name] = _to_ros1(getattr(obj, name.lower()), ts1)
    return cls(**kw)


def write_ros1(path: Path, **kw) -> Path:
    """A ROS 1 bag (Noetic types, Header with seq) with the older ``/camera/...`` names."""
    ts2 = base_typestore()
    ts1 = _ros1_store()
    with Ros1Writer(path) as w:
        conns = {}
        for topic, ty, t, msg in messages(ts=ts2, prefix="/camera", **kw):
            m1 = _to_ros1(msg, ts1)
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=ts1)
            w.write(conns[topic], t, bytes(ts1.serialize_ros1(m1, ty)))
    return path


# -- an independent MCAP reader (the spec, written for the tests' oracles) ------------
#
# Deliberately separate from dodgelab.log.mcapio: the framing walk, the chunk layout,
# the decompression and the CRC check are spelled out here from the MCAP spec, so the
# counts the tests expect do not come from the code under test.

import struct as _st  # noqa: E402
import zlib as _zlib  # noqa: E402

SPEC_MAGIC = b"\x89MCAP0\r\n"


def spec_records(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, opcode, end)`` of every top-level record of an intact file."""
    pos, out = 8, []
    while pos + 9 <= len(data) - 8:
        op = data[pos]
        (n,) = _st.unpack_from("<Q", data, pos + 1)
        out.append((pos, op, pos + 9 + n))
        pos += 9 + n
    return out


def spec_inner(records: bytes, whole: bool = True):
    """``(channels defined, [(channel_id, log_time, payload)])`` of a chunk's records;
    None when they do not parse. ``whole=False``: a prefix, the cut record dropped."""
    chans, msgs, p = set(), [], 0
    while p < len(records):
        if p + 9 > len(records):
            return (chans, msgs) if not whole else None
        op = records[p]
        (n,) = _st.unpack_from("<Q", records, p + 1)
        if p + 9 + n > len(records):
            return (chans, msgs) if not whole else None
        body = records[p + 9:p + 9 + n]
        if op == 0x04:
            chans.add(_st.unpack_from("<H", body, 0)[0])
        elif op == 0x05:
            if n < 22:
                return None
            cid, _seq, log_time = _st.unpack_from("<HIQ", body, 0)
            msgs.append((cid, log_time, bytes(body[22:])))
        p += 9 + n
    return chans, msgs


def _spec_decompress(comp: bytes, payload: bytes, usize: int, partial: bool) -> bytes | None:
    try:
        if comp == b"zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(payload)
        if comp == b"lz4":
            import lz4.frame

            if partial:
                return lz4.frame.LZ4FrameDecompressor().decompress(payload)
            return lz4.frame.decompress(payload)
        if comp == b"":
            return bytes(payload)
    except Exception:  # noqa: BLE001 - undecodable
        return None
    return None


def spec_chunk(data: bytes, pos: int, end: int, cut: int | None = None,
               indexed: bool = False):
    """Parse the chunk record ``data[pos:end]`` field by field (the framing given, the
    fields as they are in ``data``): ``(channels, messages)`` when it is good — a known
    compression, records length filling the record, content matching the CRC (or the
    uncompressed size when the CRC is 0) — else None. ``cut``: the file ends there, so
    the whole records of what the payload's prefix decompresses to (unchecked).
    ``indexed``: the framing comes from a trusted chunk index, so the payload runs to
    ``end`` whatever the records length field says."""
    stop = end if cut is None else cut
    if pos + 9 + 32 > stop:
        return None
    _t0, _t1, usize, crc, clen = _st.unpack_from("<QQQII", data, pos + 9)
    if clen > 16 or pos + 9 + 32 + clen + 8 > stop:
        return None
    comp = data[pos + 9 + 32:pos + 9 + 32 + clen]
    (rlen,) = _st.unpack_from("<Q", data, pos + 9 + 32 + clen)
    start = pos + 9 + 32 + clen + 8
    if start + rlen != end and not indexed:
        return None
    raw = _spec_decompress(comp, data[start:stop], usize, cut is not None)
    if raw is None:
        return None
    if cut is not None:
        return spec_inner(raw[:usize], whole=False)
    if (crc and _zlib.crc32(raw) != crc) or (not crc and len(raw) != usize):
        return None
    return spec_inner(raw)


def spec_summary_ok(data: bytes) -> bool:
    """Does the footer's summary CRC (non-zero) match its range of the file?"""
    if len(data) < 8 + 29 + 8 or data[-8:] != SPEC_MAGIC:
        return False
    f = len(data) - 8 - 29
    if data[f] != 0x02:
        return False
    start, _off, crc = _st.unpack_from("<QQI", data, f + 9)
    return 8 < start <= f and crc != 0 and _zlib.crc32(data[start:f + 25]) == crc


def spec_summary_channels(data: bytes) -> set[int]:
    f = len(data) - 8 - 29
    (start,) = _st.unpack_from("<Q", data, f + 9)
    out, p = set(), start
    while p + 9 <= f:
        (n,) = _st.unpack_from("<Q", data, p + 1)
        if data[p] == 0x04:
            out.add(_st.unpack_from("<H", data, p + 9)[0])
        p += 9 + n
    return out


def spec_expected(orig: bytes, damaged: bytes) -> list[tuple[int, int, bytes]]:
    """The messages a reader can recover from ``damaged`` — ``orig`` with bytes changed
    in place (same length) or cut short — per the spec: every chunk that is good in
    ``damaged`` (framing from ``orig``) and that the reader can find (its length field
    intact, or a summary whose CRC matches to index it), plus the whole
    records of a cut chunk's prefix; only messages whose channel record survives (in
    a good chunk, or in a trusted summary). Sorted."""
    cut = len(damaged) if len(damaged) < len(orig) else None
    trusted = cut is None and spec_summary_ok(damaged)
    chans: set[int] = spec_summary_channels(damaged) if trusted else set()
    msgs: list[tuple[int, int, bytes]] = []
    for pos, op, end in spec_records(orig):
        if op != 0x06:
            continue
        if cut is not None and pos >= cut:
            break
        if cut is not None and end > cut:
            got = spec_chunk(damaged, pos, end, cut=cut)
        else:
            # a reader finds a chunk by its index, or by its length field (the opcode
            # byte alone garbled, the CRC still decides)
            found = trusted or damaged[pos + 1:pos + 9] == orig[pos + 1:pos + 9]
            got = spec_chunk(damaged, pos, end, indexed=trusted) if found else None
        if got is not None:
            chans |= got[0]
            msgs.extend(got[1])
    return sorted(m for m in msgs if m[0] in chans)
