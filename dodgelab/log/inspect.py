"""``dodgelab info``: what a recording holds, and (``check``) whether every message decodes."""

from __future__ import annotations

from typing import Any

import numpy as np

from dodgelab.errors import DodgelabError, EncodingError
from dodgelab.log import decode
from dodgelab.log.reader import (
    IMAGE_ROLES,
    Recording,
    add_static_edges,
    camera_mount,
    with_config_mount,
)
from dodgelab.log.topics import ROLES, TopicRef


def median(a: np.ndarray) -> float:
    """``np.median`` of a finite 1-D array, without importing ``numpy.ma`` (which
    ``np.median`` does, ~0.09 s of the ``info`` path): the middle element, or the mean of
    the middle two added and halved in float64 as ``np.mean`` does."""
    s = np.sort(np.asarray(a).ravel())
    n = len(s)
    if n % 2:
        return float(s[n // 2])
    return (float(s[n // 2 - 1]) + float(s[n // 2])) / 2.0


def _gaps(stamps: np.ndarray, factor: float = 1.5) -> dict[str, Any]:
    """Dropped-frame gaps: intervals longer than ``factor`` x the median interval."""
    if len(stamps) < 3:
        return {"count": 0, "dropped_frames": 0, "largest_ms": 0.0}
    d = np.diff(np.sort(stamps)).astype(float)
    med = median(d)
    if med <= 0:
        return {"count": 0, "dropped_frames": 0, "largest_ms": 0.0}
    big = d > factor * med
    dropped = int(np.sum(np.round(d[big] / med) - 1))
    return {"count": int(big.sum()), "dropped_frames": dropped,
            "largest_ms": round(float(d.max()) * 1e-6, 3),
            "median_interval_ms": round(med * 1e-6, 3)}


def info(rec: Recording, check: bool = False) -> dict[str, Any]:
    """Summarise ``rec`` in one pass: topics, counts, rates, duration, roles, gaps, clocks.

    With ``check`` every message of every mapped role is decoded to numpy and the
    result gains ``check`` (``{role: {decoded, failed}}``), image sizes/encodings and
    the depth valid fraction, and ``mount``: the camera mount the static tree gives
    (root frame, camera frame, translation) and when its last ``tf_static`` message
    came relative to the first image (a late one is reported: frames wait for it at
    most ``log.tf_static_wait_ms``).
    """
    log_t: dict[str, list[int]] = {}
    hdr_t: dict[str, list[int]] = {}
    for topic, log_ns, stamp in rec.headers():
        log_t.setdefault(topic, []).append(log_ns)
        if stamp is not None:
            hdr_t.setdefault(topic, []).append(stamp)
    all_log = [t for ts in log_t.values() for t in ts]
    t_start = min(all_log) if all_log else 0
    t_end = max(all_log) if all_log else 0
    topics = []
    for name in sorted(rec.topics):
        ts = np.asarray(log_t.get(name, []), np.int64)
        hs = np.asarray(hdr_t.get(name, []), np.int64)
        basis = hs if len(hs) == len(ts) and len(hs) > 1 else ts
        span = (basis.max() - basis.min()) * 1e-9 if len(basis) > 1 else 0.0
        rate = (len(basis) - 1) / span if span > 0 else 0.0
        topics.append({"name": name, "type": rec.topics[name], "count": int(len(ts)),
                       "rate_hz": round(float(rate), 3)})
    out: dict[str, Any] = {
        "path": str(rec.path),
        "format": rec.kind,
        "duration_s": round((t_end - t_start) * 1e-9, 6),
        "start_ns": int(t_start),
        "end_ns": int(t_end),
        "messages": int(len(all_log)),
        "topics": topics,
        "roles": dict(rec.roles),
        "missing_roles": [r for r in ROLES if r not in rec.roles],
    }
    gaps = {}
    for role in ("rgb", "depth", "uav", "wrist"):
        if role in rec.roles:
            t = TopicRef.parse(rec.roles[role]).topic
            s = np.asarray(hdr_t.get(t) or log_t.get(t, []), np.int64)
            gaps[role] = _gaps(s)
            limit = (rec.config.camera_max_gap_ms if role in IMAGE_ROLES
                     else rec.config.pose_max_gap_ms)
            gaps[role]["limit_ms"] = limit
            gaps[role]["over_limit"] = bool(gaps[role]["largest_ms"] > limit)
    out["gaps"] = gaps
    # clock hints: median (log_time - header.stamp) per role; a camera/mocap difference in
    # these medians hints at an offset between the clocks that stamped them.
    lat = {}
    for role, ref in rec.roles.items():
        t = TopicRef.parse(ref).topic
        if t in hdr_t and len(hdr_t[t]) == len(log_t[t]):
            d = np.asarray(log_t[t], np.int64) - np.asarray(hdr_t[t], np.int64)
            lat[role] = round(median(d) * 1e-6, 3)
    hints = {"log_minus_stamp_ms": lat}
    if "rgb" in lat and "uav" in lat:
        hints["camera_vs_mocap_ms"] = round(lat["rgb"] - lat["uav"], 3)
    if rec.kind in ("mcap", "rosbag2-mcap") and "rgb" in rec.roles and "uav" in rec.roles:
        ct = np.asarray(hdr_t.get(TopicRef.parse(rec.roles["rgb"]).topic, []), np.int64)
        mt = np.asarray(hdr_t.get(TopicRef.parse(rec.roles["uav"]).topic, []), np.int64)
        if len(ct) and len(mt):
            hints["stamp_start_difference_ms"] = round((int(mt.min()) - int(ct.min())) * 1e-6, 3)
    out["clock"] = hints
    state = rec.scan_state
    out["damage"] = {
        "damaged": bool(state and state.damaged),
        "summary": state.summary_line() if state else "",
        "events": [{"kind": d.kind, "offset": d.offset, "detail": d.detail}
                   for d in (state.damage if state else [])],
        "recovered_messages": state.messages if state else None,
        "complete": state.complete if state else None,
    }
    if rec.scenario is not None:
        sc = rec.scenario
        out["scenario"] = {k: sc[k] for k in sorted(sc) if not isinstance(sc[k], (dict, list))}
    if check:
        out["check"], out["images"], out["mount"] = _check(rec)
        state = rec.scan_state
        out["damage"]["damaged"] = bool(state and state.damaged)
        out["damage"]["summary"] = state.summary_line() if state else ""
    return out


def _check(rec: Recording) -> tuple[dict[str, dict[str, int]], dict[str, Any],
                                    dict[str, Any] | None]:
    """Decode every message of every mapped role to numpy; count successes and failures;
    rebuild the camera mount from every ``tf_static`` message."""
    res: dict[str, dict[str, int]] = {r: {"decoded": 0, "failed": 0} for r in rec.roles}
    images: dict[str, Any] = {}
    errors: dict[str, str] = {}
    roles_of = rec.role_of()
    edges: dict[str, tuple[str, np.ndarray]] = {}
    tf_log: list[int] = []
    first_image: int | None = None
    cam_frame: str | None = None
    nonfinite: dict[str, tuple[int, str, int]] = {}  # role -> (count, topic, first log ns)
    first_rgb: tuple[int, int] | None = None
    for m in rec.messages(set(roles_of)):
        for role, body in roles_of[m.topic]:
            try:
                if isinstance(m.msg, Exception):
                    raise m.msg
                shape = _decode_role(role, body, m.msg, m.topic, images, edges)
                if shape is False:  # a non-finite pose: a gap, unless every one is
                    n, tp, t0 = nonfinite.get(role, (0, m.topic, m.log_ns))
                    nonfinite[role] = (n + 1, tp, t0)
                    continue
                if role == "rgb" and first_rgb is None:
                    first_rgb = shape
                elif role == "depth" and first_rgb is not None and shape != first_rgb:
                    raise EncodingError(
                        f"{m.topic}: depth {shape[1]}x{shape[0]} differs from colour "
                        f"{first_rgb[1]}x{first_rgb[0]}: depth must be aligned to colour "
                        "(align_depth.enable:=true)")
                res[role]["decoded"] += 1
                if role == "tf_static":
                    tf_log.append(m.log_ns)
                elif role in IMAGE_ROLES and first_image is None:
                    first_image = m.log_ns
                elif role == "camera_info" and cam_frame is None:
                    cam_frame = str(m.msg.header.frame_id).lstrip("/")  # type: ignore[attr-defined]
            except (DodgelabError, Exception) as exc:  # noqa: BLE001 - counted, reported
                res[role]["failed"] += 1
                errors.setdefault(role, f"{str(exc)[:200]} (first bad message: {m.topic} at "
                                  f"log time {m.log_ns * 1e-9:.6f} s)")
    for role, (n, tp, t0) in nonfinite.items():
        res[role]["nonfinite"] = n
        if res[role]["decoded"] == 0:
            res[role]["failed"] += n
            errors.setdefault(role, f"{tp}: every {role} pose is NaN/inf or has a zero "
                              f"quaternion (first bad message: {tp} at log time "
                              f"{t0 * 1e-9:.6f} s)")
    for role in IMAGE_ROLES:
        if role in images:
            im = images[role]
            if role == "depth" and im.get("pixels"):
                im["valid_fraction"] = round(im.pop("valid") / im.pop("pixels"), 4)
            im["sizes"] = sorted(im["sizes"])
            im["encodings"] = sorted(im["encodings"])
    if errors:
        images["errors"] = errors
    return res, images, _mount(rec, edges, cam_frame, tf_log, first_image)


def _mount(rec: Recording, edges: dict[str, tuple[str, np.ndarray]], cam_frame: str | None,
           tf_log: list[int], first_image: int | None) -> dict[str, Any] | None:
    if "tf_static" not in rec.roles and not rec.config.camera_mount:
        return None
    found = camera_mount(with_config_mount(edges, rec.config, cam_frame), cam_frame)
    late = (max(tf_log) - first_image) * 1e-9 if tf_log and first_image is not None else None
    out: dict[str, Any] = {
        "tf_static_messages": len(tf_log),
        "last_tf_static_after_first_image_s": None if late is None else round(late, 6),
        "late": bool(late is not None and late * 1e3 > rec.config.tf_static_wait_ms),
        "from_config": bool(rec.config.camera_mount),
        "camera_frame": found[0] if found else cam_frame,
        "root_frame": found[1] if found else None,
        "translation_m": [round(float(x), 6) for x in found[2][:3, 3]] if found else None,
    }
    return out


def _decode_role(role: str, body: str | None, msg: object, topic: str,
                 images: dict[str, Any], edges: dict[str, tuple[str, np.ndarray]]
                 ) -> tuple[int, int] | bool | None:
    """Decode one message of ``role`` to numpy (raises when it cannot be): image notes go
    to ``images``, tf_static transforms into the static tree ``edges``. Returns an
    image's (height, width), False for a non-finite pose, else None."""
    if role == "rgb":
        a = decode.color_image(msg, topic)
        _note(images, role, a, msg)
        return a.shape[:2]
    if role == "depth":
        d = decode.depth_image(msg, topic)
        im = _note(images, role, d, msg)
        im["valid"] = im.get("valid", 0) + int(np.count_nonzero(d > 0))
        im["pixels"] = im.get("pixels", 0) + int(d.size)
        return d.shape[:2]
    elif role == "camera_info":
        decode.camera_info(msg)
    elif role == "tf_static":  # decoded into the static tree, all of it or none
        new: dict[str, tuple[str, np.ndarray]] = {}
        add_static_edges(new, msg)
        edges.update(new)
    elif role in ("uav", "wrist", "projectile"):
        if body is not None:
            got = [(p, q) for n, p, q in decode.rigid_bodies(msg) if n == body]
            if not got:
                raise ValueError(f"body {body} not in this rigid_bodies message")
            p, q = got[0]
        else:
            _t, p, q = decode.pose(msg)
        if not decode.finite_pose(p, q):
            return False
    elif role == "keypoints":
        decode.keypoints2d(msg)
    else:  # gt_* and others: deserialisation succeeded
        pass


def _note(images: dict[str, Any], role: str, arr: np.ndarray, msg: object) -> dict[str, Any]:
    im = images.setdefault(role, {"sizes": set(), "encodings": set()})
    im["sizes"].add(f"{arr.shape[1]}x{arr.shape[0]}")
    enc = getattr(msg, "encoding", None) or getattr(msg, "format", "")
    im["encodings"].add(str(enc))
    return im
