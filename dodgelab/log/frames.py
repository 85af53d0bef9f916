"""Frame assembly: one time-ordered pass of decoded messages in, paired RGB-D frames out.

:class:`FrameAssembler` is what :meth:`dodgelab.log.reader.Recording.iter_frames` runs:
it pairs colour with depth by header stamp, waits until the UAV pose, the keypoints
and the static tree covering a frame have arrived (bounded by log time), attaches the
interpolated camera pose and the nearest keypoints, and accumulates poses, keypoints
and ground truth into a :class:`dodgelab.log.reader.RecordingData` sink.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from dodgelab.errors import EncodingError
from dodgelab.log import decode
from dodgelab.log.poses import interpolate, make_track, matmul, matrix, y_up_to_z_up
from dodgelab.log.reader import (
    IMAGE_ROLES,
    POSE_ROLES,
    Message,
    RecordingData,
    _at,
    _stamp_of,
    add_static_edges,
    camera_mount,
    empty_data,
    with_config_mount,
)
from dodgelab.log.topics import GT_PREFIX, TopicRef
from dodgelab.types import Keypoints2D, RgbdFrame

if TYPE_CHECKING:
    from dodgelab.log.reader import Recording

#: How long past a frame's stamp (log time) it waits for the UAV pose and keypoints.
_WAIT_NS = 500_000_000


class FrameAssembler:
    """The pass state of :meth:`Recording.iter_frames` (see its docstring).

    ``push(message)`` absorbs one message and yields the frames it completes;
    ``finish()`` yields the rest and finalises the sink (tracks, keypoints, mount,
    ground truth). ``wanted`` is the set of topics the pass needs.
    """

    def __init__(self, rec: Recording, images: bool = True,
                 sink: RecordingData | None = None, decode_rgb: bool | str = True) -> None:
        self.rec = rec
        cfg = self.cfg = rec.config
        self.decode_rgb = decode_rgb
        self.tol = int(cfg.pair_tolerance_ms * 1e6)
        self.kp_tol = int(cfg.keypoint_tolerance_ms * 1e6)
        self.offset_ns = int(cfg.mocap_offset_ms * 1e6)
        self.y_up = cfg.mocap_up_axis == "y"  # turned to Z up in absorb()
        self.roles = rec.roles
        self.roles_of = rec.role_of()
        wanted = set(self.roles_of)
        if not images:
            wanted -= {TopicRef.parse(self.roles[r]).topic for r in IMAGE_ROLES
                       if r in self.roles}
        self.wanted = wanted
        #: topics read only as whole poses (every role a pose role without a body name):
        #: their PoseStamped messages come as decode.PoseSample
        self.pose_topics = frozenset(
            t for t, rs in self.roles_of.items()
            if rs and all(r in POSE_ROLES and b is None for r, b in rs))
        self.sink = sink if sink is not None else empty_data()
        st = self.st = self.sink.stats
        st.setdefault("decoded", {})
        st.setdefault("failed", {})
        st.setdefault("unpaired", 0)
        self.pose_t: dict[str, list[int]] = {r: [] for r in POSE_ROLES}
        self.pose_p: dict[str, list[np.ndarray]] = {r: [] for r in POSE_ROLES}
        self.pose_q: dict[str, list[np.ndarray]] = {r: [] for r in POSE_ROLES}
        self.tf_edges: dict[str, tuple[str, np.ndarray]] = {}
        self.tf_topic = TopicRef.parse(self.roles["tf_static"]).topic \
            if "tf_static" in self.roles else None
        self.tf_expected = rec.counts.get(self.tf_topic, 0) if self.tf_topic else 0
        self.tf_wait = int(cfg.tf_static_wait_ms * 1e6)
        self.tf_seen = 0
        self.tf_dirty = bool(cfg.camera_mount)
        self.tf_used = False
        self.pend_rgb: list[tuple[int, Any]] = []
        self.pend_depth: list[tuple[int, Any]] = []
        self.ready: list[tuple[int, Any, Any]] = []  # paired (stamp, rgb, depth)
        self.kp_stamps: list[int] = []
        self.kp_by_stamp: dict[int, Keypoints2D] = {}
        self.has_depth = "depth" in self.roles and images
        self.has_rgb = "rgb" in self.roles and images
        self.has_uav = "uav" in self.roles
        self.has_kp = "keypoints" in self.roles
        self.index = 0
        self.last_log = 0
        self.cam_frame: str | None = None

    # -- one message in ---------------------------------------------------------
    def push(self, m: Message) -> Iterator[RgbdFrame]:
        """Absorb ``m`` (every role its topic maps) and yield the frames now complete."""
        st = self.st
        self.last_log = m.log_ns
        if m.topic == self.tf_topic:
            self.tf_seen += 1
        for role, body in self.roles_of.get(m.topic, []):
            if role == "tf_static":
                self.tf_dirty = True
            if isinstance(m.msg, Exception):
                st["failed"][role] = st["failed"].get(role, 0) + 1
                continue
            try:
                self.absorb(role, body, m)
            except EncodingError as exc:
                raise _at(exc, m.topic, m.log_ns) from None
            except Exception:  # noqa: BLE001 - one malformed message: count it, go on
                st["failed"][role] = st["failed"].get(role, 0) + 1
                continue
            st["decoded"][role] = st["decoded"].get(role, 0) + 1
            sink = self.sink
            if role == "camera_info" and self.cam_frame is None and sink.camera is not None:
                self.cam_frame = sink.camera.frame_id
                self.tf_dirty = True  # the mount is looked up from this frame
            if self.rec.t0_ns is None and role in ("rgb", "depth", "uav"):
                self.rec.t0_ns = _stamp_of(m.msg)
        self.pair()
        yield from self.flush(False)

    def absorb(self, role: str, body: str | None, m: Message) -> None:
        """Add one message to the pass state; mocap stamps get ``log.mocap_offset_ms`` here
        (once), so every later lookup is on the camera's clock."""
        msg, sink = m.msg, self.sink
        if role == "rgb":
            self.pend_rgb.append((decode.stamp_ns(msg.header), msg))
        elif role == "depth":
            self.pend_depth.append((decode.stamp_ns(msg.header), msg))
        elif role == "camera_info":
            if sink.camera is None:
                sink.camera = decode.camera_info(msg)
        elif role == "tf_static":
            add_static_edges(self.tf_edges, msg)
        elif role in POSE_ROLES:
            if body is not None:
                t = decode.stamp_ns(msg.header) + self.offset_ns
                samples = [(t, p, q) for name, p, q in decode.rigid_bodies(msg) if name == body]
            elif isinstance(msg, decode.PoseSample):
                samples = [(msg.t_ns + self.offset_ns, msg.p, msg.q)]
            else:
                t, p, q = decode.pose(msg)
                samples = [(t + self.offset_ns, p, q)]
            if self.y_up:
                samples = [(t, *y_up_to_z_up(p, q)) for t, p, q in samples]
            for t, p, q in samples:
                if not decode.finite_pose(p, q):  # a lost body: a gap, counted
                    bad = sink.stats.setdefault("nonfinite_poses", {})
                    if role not in bad:
                        bad[role] = {"count": 0, "first_log_ns": int(m.log_ns),
                                     "topic": m.topic}
                    bad[role]["count"] += 1
                    continue
                self.pose_t[role].append(t)
                self.pose_p[role].append(p)
                self.pose_q[role].append(q)
        elif role == "keypoints":
            kp = decode.keypoints2d(msg)
            if kp.stamp_ns not in self.kp_by_stamp:
                bisect.insort(self.kp_stamps, kp.stamp_ns)
            self.kp_by_stamp[kp.stamp_ns] = kp
        elif role.startswith(GT_PREFIX):
            sink.gt.absorb(role, msg)

    # -- pairing and emission -------------------------------------------------------
    def pair(self) -> None:
        """Move colour/depth pairs within ``log.pair_tolerance_ms`` to the ready queue."""
        pend_rgb, pend_depth, ready = self.pend_rgb, self.pend_depth, self.ready
        if not self.has_depth:
            ready.extend((s, m, None) for s, m in pend_rgb)
            pend_rgb.clear()
            return
        if not self.has_rgb:
            ready.extend((s, None, m) for s, m in pend_depth)
            pend_depth.clear()
            return
        while pend_rgb and pend_depth:
            (sr, mr), (sd, md) = pend_rgb[0], pend_depth[0]
            if abs(sr - sd) <= self.tol:
                ready.append((sr, mr, md))
                pend_rgb.pop(0)
                pend_depth.pop(0)
            elif sr < sd:
                pend_rgb.pop(0)
                self.st["unpaired"] += 1
            else:
                pend_depth.pop(0)
                self.st["unpaired"] += 1

    def frame_ready(self, stamp: int, final: bool) -> bool:
        """Has everything a frame at ``stamp`` waits for arrived (or waited long enough)?"""
        if final:
            return True
        last_log = self.last_log
        if self.tf_seen < self.tf_expected and last_log < stamp + self.tf_wait:
            return False  # the static tree is not complete yet
        ut = self.pose_t["uav"]
        if self.has_uav and (not ut or ut[-1] < stamp) and last_log < stamp + _WAIT_NS:
            return False
        return not (self.has_kp and (not self.kp_stamps
                                     or self.kp_stamps[-1] < stamp - self.kp_tol)
                    and last_log < stamp + _WAIT_NS)

    def flush(self, final: bool) -> Iterator[RgbdFrame]:
        """Emit the ready frames whose wait is over (all of them when ``final``)."""
        ready = self.ready
        while ready and self.frame_ready(ready[0][0], final):
            s, mr, md = ready.pop(0)
            try:
                f = self.emit(s, mr, md)
            except EncodingError as exc:
                topics = "/".join(TopicRef.parse(self.roles[r]).topic for r in IMAGE_ROLES
                                  if r in self.roles)
                raise _at(exc, topics, s, "header stamp") from None
            yield f

    def emit(self, stamp: int, rgb_msg: Any, depth_msg: Any) -> RgbdFrame:
        """Decode one pair into an :class:`RgbdFrame` with its camera pose and keypoints."""
        roles, sink, cfg = self.roles, self.sink, self.cfg
        encoded = decode.encoded_color(rgb_msg) if rgb_msg is not None else None
        want = self.decode_rgb is True or (self.decode_rgb == "raw" and encoded is None)
        rgb = decode.color_image(rgb_msg, roles.get("rgb", "")) \
            if rgb_msg is not None and want else None
        depth = decode.depth_image(depth_msg, roles.get("depth", "")) \
            if depth_msg is not None else None
        if rgb is not None:
            shape = rgb.shape[:2]
        elif rgb_msg is not None and hasattr(rgb_msg, "height"):
            shape = (int(rgb_msg.height), int(rgb_msg.width))
        elif rgb_msg is not None:  # compressed colour not decoded: its header's size
            shape = decode.compressed_size(rgb_msg.data)
        else:
            shape = None
        if shape is not None and depth is not None and shape != depth.shape:
            raise EncodingError(
                f"colour {shape[1]}x{shape[0]} and depth {depth.shape[1]}x"
                f"{depth.shape[0]} differ: depth must be aligned to colour "
                "(align_depth.enable:=true); map the aligned topic with --topic depth=...")
        T_wc = None
        self.update_mount(stamp)
        ts_u = self.pose_t["uav"]
        if self.has_uav and ts_u and sink.T_uav_cam is not None:
            # interpolate from the samples around the stamp only (O(1) per frame)
            k = bisect.bisect_left(ts_u, stamp)
            lo, hi = max(0, k - 4), min(len(ts_u), k + 4)
            gap = int(cfg.pose_max_gap_ms * 1e6)
            T_u = camera_pose(ts_u[lo:hi], self.pose_p["uav"][lo:hi],
                              self.pose_q["uav"][lo:hi], stamp, gap)
            if T_u is not None:
                T_wc = matmul(T_u, sink.T_uav_cam)
                self.tf_used = True
        kp = None
        kps = self.kp_stamps
        if self.has_kp and kps:  # the nearest keypoint message within the tolerance
            j = bisect.bisect_left(kps, stamp)
            near = [k for k in (j - 1, j) if 0 <= k < len(kps)]
            best = min(near, key=lambda k: abs(kps[k] - stamp))
            if abs(kps[best] - stamp) <= self.kp_tol:
                kp = self.kp_by_stamp[kps[best]]
        f = RgbdFrame(stamp_ns=stamp, rgb=rgb, depth_m=depth, camera=sink.camera,
                      T_world_cam=T_wc, keypoints=kp, index=self.index, rgb_encoded=encoded,
                      depth_png=decode.depth_png(depth_msg) if depth is not None else None)
        self.index += 1
        return f

    def update_mount(self, stamp: int | None) -> None:
        """Recompute the camera mount after new static edges; a change after frames
        were emitted with the old mount is recorded (stamp None: after the pass)."""
        if not self.tf_dirty:
            return
        self.tf_dirty = False
        mount = camera_mount(with_config_mount(self.tf_edges, self.cfg, self.cam_frame),
                             self.cam_frame)
        new = mount[2] if mount is not None else None
        sink = self.sink
        old = sink.T_uav_cam
        if new is None or (old is not None and np.array_equal(new, old)):
            return
        if old is not None and self.tf_used:
            self.st.setdefault("tf_mount_changes", []).append(
                {"after_frames": self.index, "stamp_ns": stamp,
                 "shift_m": round(float(np.linalg.norm(new[:3, 3] - old[:3, 3])), 6)})
        sink.T_uav_cam = new

    # -- end of the pass ------------------------------------------------------------
    def finish(self) -> Iterator[RgbdFrame]:
        """Yield the frames still waiting, then finalise the sink."""
        st, sink = self.st, self.sink
        left = len(self.pend_rgb) + len(self.pend_depth)
        st["unpaired"] += left if self.has_rgb and self.has_depth else 0
        self.pair()
        yield from self.flush(True)
        for r in POSE_ROLES:
            if self.pose_t[r]:
                sink.tracks[r] = make_track(r, np.asarray(self.pose_t[r]),
                                            self.pose_p[r], self.pose_q[r])
            elif r in st.get("nonfinite_poses", {}):
                b = st["nonfinite_poses"][r]
                raise _at(EncodingError(f"{b['topic']}: every {r} pose is NaN/inf or has a "
                                        f"zero quaternion ({b['count']} messages)"),
                          b["topic"], b["first_log_ns"])
        sink.keypoints[:] = [self.kp_by_stamp[s] for s in self.kp_stamps]
        self.update_mount(None)
        if self.rec.scan_state is not None:
            st["damage"] = self.rec.scan_state.summary_line()
        sink.gt.finalize()


_ID_Q = np.array([0.0, 0.0, 0.0, 1.0])


def _sq4(q: list[float], shape: tuple[int, ...]) -> float:
    """q · q as :func:`dodgelab.quaternion.normalize` sums it: numpy's einsum over an
    array of ``shape`` (its summation order is numpy's, so it is called, not copied)."""
    a = np.array(q, float).reshape(shape)
    return float(np.einsum("...k,...k->...", a, a).reshape(-1)[0])


def _normalized(q: list[float], shape: tuple[int, ...]) -> list[float]:
    """:func:`dodgelab.quaternion.normalize` of one quaternion, as plain floats."""
    n = math.sqrt(_sq4(q, shape))
    return [x / n for x in q] if n > 0 else [0.0, 0.0, 0.0, 1.0]


def camera_pose(ts: list[int], P: list[np.ndarray], Q: list[np.ndarray], stamp: int,
                max_gap_ns: int) -> np.ndarray | None:
    """The 4x4 pose at ``stamp`` from a few samples around it, or None outside them or in
    a gap longer than ``max_gap_ns``: bit for bit ``matrix(*interpolate(make_track(...),
    [stamp], max_gap_ns))`` (linear position, slerp), computed on plain floats for the
    one stamp; only the quaternion sums go through numpy (in numpy's order). Samples not
    strictly increasing take that numpy path itself."""
    n = len(ts)
    if n < 2 or any(ts[j] >= ts[j + 1] for j in range(n - 1)):
        tr = make_track("uav", ts, P, Q)
        p, q, ok = interpolate(tr, np.array([stamp]), max_gap_ns)
        return matrix(p[0], q[0]) if ok[0] else None
    i = min(max(bisect.bisect_right(ts, stamp) - 1, 0), n - 2)
    t0, t1 = ts[i], ts[i + 1]
    if not (ts[0] <= stamp <= ts[-1] and t1 - t0 <= max_gap_ns):
        return None
    # make_track's unit quaternions (np.linalg.norm over the rows, as it does)
    Qs = np.asarray([Q[i], Q[i + 1]], float).reshape(2, 4)
    nq = np.linalg.norm(Qs, axis=1, keepdims=True)
    Qs = np.where(nq > 0, Qs / np.where(nq > 0, nq, 1), _ID_Q).tolist()
    w = min(max((stamp - t0) / float(t1 - t0), 0.0), 1.0)
    pa = np.asarray(P[i], float).reshape(3).tolist()
    pb = np.asarray(P[i + 1], float).reshape(3).tolist()
    p = [a * (1 - w) + b * w for a, b in zip(pa, pb, strict=True)]
    # slerp (dodgelab.quaternion.slerp) on rows of shape (1, 4)
    q0 = _normalized(Qs[0], (1, 4))
    q1 = _normalized(Qs[1], (1, 4))
    a0 = np.array(q0).reshape(1, 4)
    dot = float(np.einsum("...k,...k->...", a0, np.array(q1).reshape(1, 4))[0])
    if dot < 0:
        q1 = [-x for x in q1]
    dot = min(abs(dot), 1.0)
    omega = math.acos(dot)
    so = math.sin(omega)
    if so < 1e-9:
        ca, cb = 1.0 - w, w
    else:
        ca, cb = math.sin((1.0 - w) * omega) / so, math.sin(w * omega) / so
    q = _normalized([ca * x + cb * y for x, y in zip(q0, q1, strict=True)], (1, 4))
    # matrix(p, q): quat_to_matrix normalises the (4,) quaternion again
    x, y, z, ww = _normalized(q, (4,))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = ww * x, ww * y, ww * z
    return np.array([[1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy), p[0]],
                     [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx), p[1]],
                     [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy), p[2]],
                     [0.0, 0.0, 0.0, 1.0]])
