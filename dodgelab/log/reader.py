"""Open any recording, map its topics to roles, and read it in one time-ordered pass.

Inputs: a bare ``.mcap``; a rosbag2 folder (MCAP or sqlite3 storage); a ROS 1 ``.bag``.
MCAP files are scanned with :mod:`dodgelab.log.mcapio` (fast, and recovers damaged
files); sqlite3 and ROS 1 bags go through rosbags' ``AnyReader``. Message definitions
embedded in the bag win over the stock type store.

Example::

    rec = open_recording("trial.mcap", topics={"rgb": "/cam/color"})
    data = rec.read()                 # frames (RGB-D + pose + keypoints), tracks, gt
    for frame in rec.iter_frames():   # or streamed, one pass, bounded memory
        ...
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from dodgelab.config import LogConfig
from dodgelab.errors import (
    DamagedRecordingError,
    DodgelabError,
    EncodingError,
    InputNotFoundError,
    MissingRoleError,
    NotARecordingError,
)
from dodgelab.log import decode
from dodgelab.log.mcapio import ScanState, read_metadata, scan_mcap, summary_of
from dodgelab.log.poses import chain_transform, matrix
from dodgelab.log.topics import GT_PREFIX, RIGID_BODIES, ROLES, TopicRef, detect_roles
from dodgelab.log.typestore import (
    base_typestore,
    check_store_name,
    embedded_typestore,
    norm_type_name,
)
from dodgelab.types import CameraModel, Keypoints2D, PoseTrack, RgbdFrame

POSE_ROLES = ("uav", "wrist", "projectile")
IMAGE_ROLES = ("rgb", "depth")


@dataclass
class Message:
    """One message of the pass: role (or None), topic, type, log time and the decoded object."""

    role: str | None
    topic: str
    msgtype: str
    log_ns: int
    msg: Any


@dataclass
class GroundTruth:
    """Ground-truth topics (``/dodgelab/gt/...``), used only for scoring."""

    releases: list[dict[str, Any]] = field(default_factory=list)  # {t_ns, p, v, hand, person_id}
    projectile_t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    projectile_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    projectile_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    projectile_in_flight: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    projectile_in_view: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    joints_t_ns: list[int] = field(default_factory=list)
    joints: list[list[tuple[int, np.ndarray]]] = field(default_factory=list)  # per stamp

    _pt: list = field(default_factory=list, repr=False)
    _pp: list = field(default_factory=list, repr=False)
    _pv: list = field(default_factory=list, repr=False)
    _pf: list = field(default_factory=list, repr=False)
    _pw: list = field(default_factory=list, repr=False)

    @property
    def present(self) -> bool:
        return bool(self.releases) or len(self.projectile_t_ns) > 0 or bool(self.joints_t_ns)

    def absorb(self, role: str, msg: Any) -> None:
        """Add one ground-truth message of role ``gt_<name>``."""
        name = role[len(GT_PREFIX):]
        t = decode.stamp_ns(msg.header)
        if name == "release":
            self.releases.append({
                "t_ns": t, "hand": str(msg.hand), "person_id": int(msg.person_id),
                "p": np.array([msg.position.x, msg.position.y, msg.position.z]),
                "v": np.array([msg.velocity.x, msg.velocity.y, msg.velocity.z])})
        elif name == "projectile":
            self._pt.append(t)
            self._pp.append((msg.position.x, msg.position.y, msg.position.z))
            self._pv.append((msg.velocity.x, msg.velocity.y, msg.velocity.z))
            self._pf.append(bool(msg.in_flight))
            self._pw.append(bool(msg.in_view))
        elif name == "joints":
            self.joints_t_ns.append(t)
            self.joints.append([(int(p.track_id),
                                 np.array([[j.x, j.y, j.z] for j in p.joints]))
                                for p in msg.persons])

    def finalize(self) -> None:
        """Turn the accumulated projectile samples into arrays."""
        if self._pt:
            self.projectile_t_ns = np.asarray(self._pt, np.int64)
            self.projectile_p = np.asarray(self._pp, float)
            self.projectile_v = np.asarray(self._pv, float)
            self.projectile_in_flight = np.asarray(self._pf, bool)
            self.projectile_in_view = np.asarray(self._pw, bool)


@dataclass
class RecordingData:
    """Everything :meth:`Recording.read` collected in its one pass."""

    frames: list[RgbdFrame]
    tracks: dict[str, PoseTrack]
    keypoints: list[Keypoints2D]
    gt: GroundTruth
    camera: CameraModel | None
    T_uav_cam: np.ndarray | None
    stats: dict[str, Any]


class _Decoder:
    """Deserialise raw messages with the bag's embedded definitions, falling back to a store."""

    def __init__(self, store_name: str) -> None:
        check_store_name(store_name)  # a bad name fails at open, not at first decode
        self.store_name = store_name
        self.embedded: Typestore | None = None
        self._store_for: dict[str, Typestore] = {}
        self._standard: dict[str, bool] = {}

    def add_schemas(self, schemas: dict[str, str]) -> None:
        """Use the definitions embedded in the bag (``{type: ros2msg text}``) first."""
        self.embedded = embedded_typestore(tuple(schemas.items()))  # order: later wins
        self._store_for.clear()
        self._standard.clear()

    @property
    def fallback(self) -> Typestore:
        """The stock store (built on first use: a bag that embeds its definitions never
        needs it, and building it imports every stock ROS distribution)."""
        return base_typestore(self.store_name)

    def store(self, msgtype: str) -> Typestore:
        ts = self._store_for.get(msgtype)
        if ts is None:
            ts = self.embedded if (self.embedded is not None
                                   and msgtype in self.embedded.types) else self.fallback
            if msgtype not in ts.types:
                raise EncodingError(f"message type {msgtype} has no definition in the bag "
                                    "and is not a known ROS 2 type")
            self._store_for[msgtype] = ts
        return ts

    def cdr(self, data: bytes | memoryview, msgtype: str) -> Any:
        return self.store(msgtype).deserialize_cdr(data, msgtype)

    def standard_pose(self, msgtype: str) -> bool:
        """Is ``msgtype`` geometry_msgs/PoseStamped with the standard definition (so that
        :func:`decode.pose_stamped_cdr` reads it)?"""
        ok = self._standard.get(msgtype)
        if ok is None:
            ok = False
            if msgtype == POSE_STAMPED:
                try:
                    ts = self.store(msgtype)
                    ok = all(_fields(ts, t) == f for t, f in _STANDARD_POSE.items())
                except (KeyError, EncodingError):
                    ok = False
            self._standard[msgtype] = ok
        return ok

    def has_header(self, msgtype: str) -> bool:
        try:
            fields = self.store(msgtype).fielddefs[msgtype][1]
        except (KeyError, EncodingError):
            return False
        return bool(fields) and fields[0][0] == "header"


POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
_F64 = "float64"
#: The definitions behind :func:`decode.pose_stamped_cdr`: (field, type) per message type.
_STANDARD_POSE: dict[str, list[tuple[str, str]]] = {
    POSE_STAMPED: [("header", "std_msgs/msg/Header"), ("pose", "geometry_msgs/msg/Pose")],
    "std_msgs/msg/Header": [("stamp", "builtin_interfaces/msg/Time"), ("frame_id", "string")],
    "builtin_interfaces/msg/Time": [("sec", "int32"), ("nanosec", "uint32")],
    "geometry_msgs/msg/Pose": [("position", "geometry_msgs/msg/Point"),
                               ("orientation", "geometry_msgs/msg/Quaternion")],
    "geometry_msgs/msg/Point": [("x", _F64), ("y", _F64), ("z", _F64)],
    "geometry_msgs/msg/Quaternion": [("x", _F64), ("y", _F64), ("z", _F64), ("w", _F64)],
}


def _fields(ts: Typestore, msgtype: str) -> list[tuple[str, str]]:
    """``(name, type)`` of ``msgtype``'s fields (a sequence or array shows as ``seq``)."""
    out = []
    for name, (node, detail) in ts.fielddefs[msgtype][1]:
        kind = getattr(node, "name", str(node))
        if kind == "NAME":
            out.append((name, str(detail)))
        elif kind == "BASE":
            out.append((name, str(detail[0])))
        else:
            out.append((name, "seq"))
    return out


def _header_stamp_cdr(data: bytes | memoryview) -> int | None:
    """``header.stamp`` of a CDR message starting with std_msgs/Header, without decoding."""
    if len(data) < 12:
        return None
    little = data[1] == 1
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


class Recording:
    """An opened recording: format, topics, roles. Nothing is decoded until you read.

    Use :func:`open_recording` to make one.
    """

    def __init__(self, path: Path, kind: str, files: list[Path], config: LogConfig,
                 overrides: dict[str, str], strict: bool) -> None:
        self.path = path
        self.kind = kind  # "mcap" | "rosbag2-mcap" | "rosbag2-sqlite3" | "ros1"
        self.files = files
        self.config = config
        self.strict = strict
        self.topics: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.scan_state: ScanState | None = None
        self._decoder = _Decoder(config.typestore)
        self._rigid_bodies: dict[str, list[str]] = {}
        # channel and schema records from each file's summary: a scan that loses the
        # chunk holding them (corruption) still knows every channel
        self._summary_records: dict[Path, tuple[dict, dict]] = {}
        self._survey()
        merged = dict(detect_roles(self.topics, self._rigid_bodies))
        for role, topic in {**config.topics, **overrides}.items():
            ref = TopicRef.parse(topic)
            if ref.topic not in self.topics:
                raise MissingRoleError(
                    f"--topic {role}={topic}: no such topic in {path.name}; topics present: "
                    f"{', '.join(sorted(self.topics)) or '(none)'}")
            merged[role] = topic
        self.roles: dict[str, str] = dict(sorted(merged.items()))
        self.t0_ns: int | None = None

    # -- survey ---------------------------------------------------------------
    def _survey(self) -> None:
        if self.kind in ("mcap", "rosbag2-mcap"):
            self._survey_mcap()
        else:
            self._survey_anyreader()

    def _survey_mcap(self) -> None:
        schemas: dict[str, str] = {}
        complete = True
        for f in self.files:
            summary = summary_of(f)
            if not summary.trusted:  # absent, or failed its CRC/framing: scan instead
                complete = False
                break
            for sch in summary.schemas.values():
                schemas[sch.name] = sch.data.decode("utf-8", "replace")
            self._summary_records[f] = (dict(summary.channels), dict(summary.schemas))
            by_id = {}
            for ch in summary.channels.values():
                sch = summary.schemas.get(ch.schema_id)
                ty = norm_type_name(sch.name) if sch else ""
                self.topics[ch.topic] = ty
                by_id[ch.id] = ch.topic
            if summary.statistics:
                for cid, n in summary.statistics.channel_message_counts.items():
                    t = by_id.get(cid)
                    if t:
                        self.counts[t] = self.counts.get(t, 0) + n
                for t in by_id.values():  # a channel the statistics do not count: empty
                    self.counts.setdefault(t, 0)
            self.metadata.update(read_metadata(f, summary))
        if not complete:
            self.topics.clear()
            self.counts.clear()
            state = ScanState()
            for f in self.files:
                for ch, _m in scan_mcap(f, state):
                    self.counts[ch.topic] = self.counts.get(ch.topic, 0) + 1
                for ch in state.channels.values():
                    sch = state.schemas.get(ch.schema_id)
                    self.topics.setdefault(ch.topic, norm_type_name(sch.name) if sch else "")
                for ch in state.channels.values():
                    self.counts.setdefault(ch.topic, 0)
                for sch in state.schemas.values():
                    schemas[sch.name] = sch.data.decode("utf-8", "replace")
                self.metadata.update(state.metadata)
            self.scan_state = state
            if not self.topics or (state.messages == 0 and state.damaged):
                raise DamagedRecordingError(
                    f"{self.path}: no complete message could be recovered "
                    f"({state.summary_line() or 'empty file'})")
        self._decoder.add_schemas({norm_type_name(k): v for k, v in schemas.items()})
        rb = [t for t, ty in self.topics.items() if ty == RIGID_BODIES]
        if rb:
            for m in self._iter_mcap(set(rb), limit_per_topic=1):
                self._rigid_bodies.setdefault(m.topic, [
                    n for n, _p, _q in decode.rigid_bodies(m.msg)])

    def _anyreader(self):
        from rosbags.highlevel import AnyReader

        return AnyReader(self.files, default_typestore=self._decoder.fallback)

    def _survey_anyreader(self) -> None:
        try:
            with self._anyreader() as ar:
                for c in ar.connections:
                    self.topics[c.topic] = c.msgtype
                    self.counts[c.topic] = self.counts.get(c.topic, 0) + c.msgcount
                rb = [c for c in ar.connections if c.msgtype == RIGID_BODIES]
                for c in rb:
                    for conn, _t, raw in ar.messages(connections=[c]):
                        msg = ar.deserialize(raw, conn.msgtype)
                        self._rigid_bodies[c.topic] = [n for n, _p, _q in
                                                       decode.rigid_bodies(msg)]
                        break
        except DodgelabError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds
            raise NotARecordingError(
                f"{self.path}: cannot be read as a {self.kind} bag ({exc})") from None

    # -- raw passes -------------------------------------------------------------
    def role_of(self) -> dict[str, list[tuple[str, str | None]]]:
        """``{topic: [(role, body)]}`` for the mapped roles."""
        out: dict[str, list[tuple[str, str | None]]] = {}
        for role, ref in self.roles.items():
            r = TopicRef.parse(ref)
            out.setdefault(r.topic, []).append((role, r.body))
        return out

    def _iter_mcap(self, topics: set[str] | None, limit_per_topic: int | None = None,
                   header_only: bool = False, pose_topics: frozenset[str] = frozenset()
                   ) -> Iterator[Message]:
        total = ScanState()
        seen: dict[str, int] = {}
        for f in self.files:
            state = ScanState()
            chans, schemas = self._summary_records.get(f, ({}, {}))
            state.channels.update(chans)
            state.schemas.update(schemas)
            type_of: dict[int, str] = {}  # channel id -> message type
            for ch, m in scan_mcap(f, state, topics=topics, strict=self.strict):
                ty = type_of.get(ch.id)
                if ty is None:
                    sch = state.schemas.get(ch.schema_id)
                    ty = norm_type_name(sch.name) if sch else self.topics.get(ch.topic, "")
                    if sch:
                        type_of[ch.id] = ty
                if limit_per_topic is not None:
                    if seen.get(ch.topic, 0) >= limit_per_topic:
                        if all(seen.get(t, 0) >= limit_per_topic for t in (topics or ())):
                            return
                        continue
                    seen[ch.topic] = seen.get(ch.topic, 0) + 1
                if header_only:
                    yield Message(None, ch.topic, ty, m.log_time, m.data)
                    continue
                try:
                    if ch.topic in pose_topics and self._decoder.standard_pose(ty):
                        msg = decode.pose_stamped_cdr(m.data)
                    else:
                        msg = self._decoder.cdr(m.data, ty)
                except EncodingError:
                    raise
                except Exception as exc:  # noqa: BLE001
                    yield Message(None, ch.topic, ty, m.log_time, exc)
                    continue
                yield Message(None, ch.topic, ty, m.log_time, msg)
            total.add(state)
            total.complete = state.complete if f == self.files[0] else (total.complete
                                                                          and state.complete)
        if limit_per_topic is None:
            self.scan_state = total
            if total.damaged and self.strict:
                raise DamagedRecordingError(f"{self.path}: {total.summary_line()}")

    def _iter_anyreader(self, topics: set[str] | None) -> Iterator[Message]:
        with self._anyreader() as ar:
            conns = [c for c in ar.connections if topics is None or c.topic in topics]
            for conn, t, raw in ar.messages(connections=conns):
                try:
                    msg = ar.deserialize(raw, conn.msgtype)
                except Exception as exc:  # noqa: BLE001
                    yield Message(None, conn.topic, conn.msgtype, t, exc)
                    continue
                yield Message(None, conn.topic, conn.msgtype, t, msg)

    def messages(self, topics: set[str] | None = None,
                 pose_topics: frozenset[str] = frozenset()) -> Iterator[Message]:
        """Every decoded message of ``topics`` (all if None) in log-time order.

        A message that fails to deserialise is yielded with the exception as ``msg``.
        PoseStamped messages (standard definition) of ``pose_topics`` come as a
        :class:`decode.PoseSample` read straight from their bytes (MCAP only).
        """
        if self.kind in ("mcap", "rosbag2-mcap"):
            yield from self._iter_mcap(topics, pose_topics=pose_topics)
        else:
            yield from self._iter_anyreader(topics)

    def headers(self) -> Iterator[tuple[str, int, int | None]]:
        """``(topic, log_ns, header_stamp_ns or None)`` for every message, cheaply."""
        if self.kind in ("mcap", "rosbag2-mcap"):
            has_h: dict[str, bool] = {}
            for m in self._iter_mcap(None, header_only=True):
                h = has_h.get(m.msgtype)
                if h is None:
                    h = has_h[m.msgtype] = self._decoder.has_header(m.msgtype)
                yield m.topic, m.log_ns, _header_stamp_cdr(m.msg) if h else None
        else:
            for m in self._iter_anyreader(None):
                hdr = getattr(m.msg, "header", None)
                stamp = decode.stamp_ns(hdr) if hdr is not None and hasattr(hdr, "stamp") \
                    else None
                yield m.topic, m.log_ns, stamp

    # -- the one pass -------------------------------------------------------------
    def require(self, roles: list[str] | tuple[str, ...]) -> None:
        """Raise :class:`MissingRoleError` naming the topics present and the flag to map them."""
        empty = [r for r in roles if r in self.roles and r != "tf_static"
                 and self.counts.get(TopicRef.parse(self.roles[r]).topic, 1) == 0]
        if empty:
            r = empty[0]
            raise EncodingError(f"{self.path.name}: the {r} topic "
                                f"{TopicRef.parse(self.roles[r]).topic} holds no messages; "
                                f"map another with --topic {r}=TOPIC")
        missing = [r for r in roles if r not in self.roles
                   and not (r == "tf_static" and self.config.camera_mount)]
        if missing:
            present = ", ".join(f"{t} ({ty.rsplit('/', 1)[-1]})"
                                for t, ty in sorted(self.topics.items()))
            mount = ("; a bag without /tf_static takes the camera mount from --mount "
                     "X,Y,Z[,QX,QY,QZ,QW] or [log.camera_mount] in the config"
                     if "tf_static" in missing else "")
            raise MissingRoleError(
                f"{self.path.name}: required role(s) {', '.join(missing)} not found; topics "
                f"present: {present or '(none)'}; map one with --topic "
                f"{missing[0]}=TOPIC{mount}")

    def iter_frames(self, images: bool = True, sink: RecordingData | None = None,
                    decode_rgb: bool | str = True) -> Iterator[RgbdFrame]:
        """One time-ordered pass: yield paired RGB-D frames with pose and keypoints.

        Poses, keypoints and ground truth seen during the pass are accumulated into
        ``sink`` (see :meth:`read`). Frames are buffered only until the UAV track and
        keypoints covering their stamp have arrived, and until every ``tf_static``
        message the bag's index counts has been read (at most ``log.tf_static_wait_ms``
        of log time), so the camera mount is the whole static tree's; memory stays
        bounded. A mount that still changes after frames were emitted is reported in
        ``sink.stats["tf_mount_changes"]``.
        ``decode_rgb=False`` pairs colour with depth but leaves ``frame.rgb`` None (when
        nothing downstream looks at the pixels, e.g. recorded keypoints without Rerun);
        ``"raw"`` decodes only raw ``Image`` colour. A JPEG/PNG ``CompressedImage`` rides
        on the frame as ``frame.rgb_encoded`` either way (a view passes it on).
        """
        from dodgelab.log.frames import FrameAssembler  # it builds on this module

        asm = FrameAssembler(self, images=images, sink=sink, decode_rgb=decode_rgb)
        for m in self.messages(asm.wanted, pose_topics=asm.pose_topics):
            yield from asm.push(m)
        yield from asm.finish()

    def read(self, images: bool = True, decode_rgb: bool = True) -> RecordingData:
        """Read the whole recording in one pass (see :meth:`iter_frames`)."""
        data = empty_data()
        data.frames = list(self.iter_frames(images=images, sink=data, decode_rgb=decode_rgb))
        return data

    @property
    def scenario(self) -> dict[str, Any] | None:
        """The synthetic scenario stored in the ``dodgelab.scenario`` metadata, if any."""
        rec = self.metadata.get("dodgelab.scenario")
        if rec and "json" in rec:
            try:
                return json.loads(rec["json"])
            except json.JSONDecodeError:
                return None
        return None


def _at(exc: EncodingError, topic: str, t_ns: int, clock: str = "log time") -> EncodingError:
    """``exc`` with the topic and the time of the first bad message appended."""
    return EncodingError(f"{exc} (first bad message: {topic} at {clock} {t_ns * 1e-9:.6f} s)")


def _stamp_of(msg: Any) -> int | None:
    if isinstance(msg, decode.PoseSample):
        return msg.t_ns
    hdr = getattr(msg, "header", None)
    return decode.stamp_ns(hdr) if hdr is not None else None


def add_static_edges(edges: dict[str, tuple[str, np.ndarray]], tf_message: Any) -> None:
    """Add a TFMessage's transforms to ``edges`` (child frame -> (parent, T_parent_child));
    a later transform of the same child wins."""
    for tr in tf_message.transforms:
        _t, p, q = decode.pose(tr)
        if not decode.finite_pose(p, q):
            raise EncodingError(f"tf_static {tr.header.frame_id} -> {tr.child_frame_id}: the "
                                "transform is NaN/inf or has a zero quaternion")
        edges[tr.child_frame_id.lstrip("/")] = (tr.header.frame_id.lstrip("/"), matrix(p, q))


def with_config_mount(edges: dict[str, tuple[str, np.ndarray]], config: LogConfig,
                      cam_frame: str | None) -> dict[str, tuple[str, np.ndarray]]:
    """``edges`` plus the ``log.camera_mount`` edge (parent -> child, child "" = the
    camera frame ``cam_frame``), which wins over the bag's transform of that child."""
    m = config.camera_mount
    child = (m.get("child") or cam_frame or "camera_color_optical_frame") if m else ""
    if not child:
        return edges
    out = dict(edges)
    out[child.lstrip("/")] = (str(m["parent"]).lstrip("/"), matrix(
        np.asarray(m["translation"], float), np.asarray(m["quaternion"], float)))
    return out


def camera_mount(edges: dict[str, tuple[str, np.ndarray]], cam_frame: str | None
                 ) -> tuple[str, str, np.ndarray] | None:
    """``(camera frame, root frame, T_root_camera)`` of the static tree ``edges``: the
    chain from ``cam_frame`` (camera_info's frame_id), else from the RealSense names;
    None when none of them is in the tree. The root is the mocap body's frame."""
    for cf in (cam_frame, "camera_color_optical_frame", "camera_link"):
        if cf and (res := chain_transform(edges, cf)) is not None:
            return cf, res[0], res[1]
    return None


def empty_data() -> RecordingData:
    """An empty :class:`RecordingData` for :meth:`Recording.iter_frames` to fill."""
    return RecordingData(frames=[], tracks={}, keypoints=[], gt=GroundTruth(), camera=None,
                         T_uav_cam=None, stats={})


def logs_in(path: str | Path) -> list[Path]:
    """The recordings ``path`` names: itself, unless it is a folder of several logs (no
    ``metadata.yaml`` of its own; its ``.mcap`` and ``.bag`` files and rosbag2 folders,
    sorted). A rosbag2 folder (with ``metadata.yaml``) is one log."""
    p = Path(path)
    if not p.is_dir() or (p / "metadata.yaml").is_file():
        return [p]
    logs = sorted([*p.glob("*.mcap"), *p.glob("*.bag"),
                   *[d for d in p.iterdir() if d.is_dir() and (d / "metadata.yaml").is_file()]])
    return logs if len(logs) > 1 else [p]


def _classify(path: Path) -> tuple[str, list[Path]]:
    if not path.exists():
        raise InputNotFoundError(f"{path}: no such file or folder; pass a .mcap, a rosbag2 "
                                 "folder or a ROS 1 .bag")
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file() and len(logs_in(path)) > 1:
            raise NotARecordingError(
                f"{path}: a folder of {len(logs_in(path))} logs, not one recording (no "
                "metadata.yaml); pass one of them, or the folder to replay/info for all")
        mcaps = sorted(path.glob("*.mcap"))
        dbs = sorted(path.glob("*.db3"))
        if meta.is_file():
            text = meta.read_text(encoding="utf-8", errors="replace")
            if "sqlite3" in text or (dbs and not mcaps):
                return "rosbag2-sqlite3", [path]
            if mcaps:
                return "rosbag2-mcap", mcaps
        if mcaps:
            return "rosbag2-mcap", mcaps
        raise NotARecordingError(f"{path}: a folder without metadata.yaml or .mcap files is "
                                 "not a rosbag2 bag")
    if path.stat().st_size == 0:
        raise NotARecordingError(f"{path}: empty file, not a recording")
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"\x89MCAP0\r\n"):
        return "mcap", [path]
    if len(head) < 8 and b"\x89MCAP0\r\n".startswith(head):
        raise NotARecordingError(f"{path}: {len(head)} bytes, too short to be an MCAP file")
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1", [path]
    if head.startswith(b"SQLite format 3"):
        return "rosbag2-sqlite3", [path.parent] if (path.parent / "metadata.yaml").is_file() \
            else [path]
    raise NotARecordingError(f"{path}: not a recording (expected MCAP, ROS 1 bag or rosbag2 "
                             "folder)")


def open_recording(path: str | Path, topics: dict[str, str] | None = None,
                   config: LogConfig | None = None, strict: bool = False) -> Recording:
    """Open ``path`` (bare .mcap, rosbag2 folder, ROS 1 .bag) and map its roles.

    ``topics`` overrides roles (``{"rgb": "/cam/image"}``; a mocap4r2 body as
    ``"/rigid_bodies#drone"``). ``strict`` makes any damage an error.
    """
    p = Path(path)
    kind, files = _classify(p)
    return Recording(p, kind, files, config or LogConfig(), topics or {}, strict)


__all__ = ["ROLES", "GroundTruth", "Message", "Recording", "RecordingData", "logs_in",
           "open_recording"]
