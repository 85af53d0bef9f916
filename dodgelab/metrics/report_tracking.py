"""``dodgelab metrics``: run PAPT over a recording's frames and score it against mocap (§IV-B).

The CLI reads the recording (``open_recording(...).read()``) and calls
:func:`run_tracking_metrics`; ``dodgelab export tum`` uses :func:`run_papt` and
:func:`joint_track` with :func:`dodgelab.export.tum.export_tracking`. No I/O here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dodgelab.config import Config, PerceptionConfig
from dodgelab.errors import MissingRoleError
from dodgelab.metrics.tracking import (
    EVO_T_MAX_DIFF,
    EVO_T_OFFSET,
    MetricsError,
    detection_range,
    latency_summary,
    prediction_error_after_release,
    reference_velocity,
    release_time_error,
    tracking_errors,
)
from dodgelab.perception.papt import Papt, PerceptionOutput
from dodgelab.types import JOINT_INDEX, PoseTrack, RgbdFrame

REFERENCE_VELOCITY_RULE = "three-point central difference of the marker track (non-uniform)"
PROJECTILE_TRACKS = ("projectile", "ball")


@dataclass
class JointTrack:
    """PAPT estimates of one joint of one person, one row per frame where it was tracked."""

    person_id: int | None
    joint: int
    t_ns: np.ndarray  # (K,) int64 frame stamps
    p: np.ndarray  # (K, 3) spline position at the frame time (world)
    v: np.ndarray  # (K, 3) spline velocity
    p_raw: np.ndarray  # (K, 3) the frame's lifted point (eq. 1) before smoothing
    t_mid_ns: np.ndarray | None = None  # (K,) centre of each frame's spline window
    v_mid: np.ndarray | None = None  # (K, 3) the spline velocity there (centred estimate)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


def _perception_config(config: Config | PerceptionConfig | None) -> PerceptionConfig:
    if config is None:
        return PerceptionConfig()
    return config.perception if isinstance(config, Config) else config


def _joint_index(joint: str | int) -> int:
    if isinstance(joint, int):
        return joint
    if joint not in JOINT_INDEX:
        from dodgelab.errors import UsageError

        raise UsageError(f"unknown joint {joint!r}; use a COCO-17 name such as right_wrist")
    return JOINT_INDEX[joint]


def run_papt(
    frames: Sequence[RgbdFrame],
    config: Config | PerceptionConfig | None = None,
    t0_ns: int | None = None,
) -> list[PerceptionOutput]:
    """One :class:`Papt` pass over ``frames`` (stamp order) with their attached keypoints."""
    cfg = _perception_config(config)
    if t0_ns is None:
        t0_ns = int(frames[0].stamp_ns) if frames else 0
    papt = Papt(cfg, t0_ns)
    return [papt.step(f, f.keypoints) for f in frames]


def joint_track(
    outputs: Sequence[PerceptionOutput], joint: str | int = "right_wrist",
    person_id: int | None = None,
) -> JointTrack:
    """The tracked ``joint`` of ``person_id`` (default: the person tracked in most frames)."""
    j = _joint_index(joint)
    if person_id is None:
        counts: dict[int, int] = {}
        for o in outputs:
            for ps in o.persons:
                if j in ps.wrists:
                    counts[ps.person_id] = counts.get(ps.person_id, 0) + 1
        person_id = max(counts, key=lambda k: (counts[k], -k)) if counts else None
    rows = []
    for o in outputs:
        k = o.joint(j, person_id) if person_id is not None else None
        if k is not None:
            vm = k.v_mid if k.v_mid is not None else np.full(3, np.nan)
            tm = o.stamp_ns + int(round((k.t_mid - k.t) * 1e9)) if np.isfinite(k.t_mid) \
                else o.stamp_ns
            rows.append((o.stamp_ns, k.p, k.v, k.p_raw, tm, vm))
    if not rows:
        z = np.zeros((0, 3))
        return JointTrack(person_id, j, np.zeros(0, np.int64), z, z.copy(), z.copy(),
                          np.zeros(0, np.int64), z.copy())
    return JointTrack(person_id, j, np.array([r[0] for r in rows], np.int64),
                      np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                      np.array([r[3] for r in rows]), np.array([r[4] for r in rows], np.int64),
                      np.array([r[5] for r in rows]))


def _gt_release_s(gt: Any, t0_ns: int) -> float | None:
    """The true release instant (s, trial-relative) from a gt mapping/object, if present."""
    if gt is None:
        return None
    get = gt.get if isinstance(gt, Mapping) else (lambda k, d=None: getattr(gt, k, d))
    for key in ("t_release_s", "release_t_s", "release_s"):
        v = get(key, None)
        if v is not None:
            return float(v)
    for key in ("t_release_ns", "release_ns", "release_stamp_ns"):
        v = get(key, None)
        if v is not None:
            return (int(v) - t0_ns) * 1e-9
    return None


def _rel_s(t_ns: np.ndarray, t0_ns: int) -> np.ndarray:
    return (np.asarray(t_ns, np.int64) - np.int64(t0_ns)).astype(float) * 1e-9


def run_tracking_metrics(
    frames: Sequence[RgbdFrame],
    tracks: Mapping[str, PoseTrack],
    config: Config | PerceptionConfig | None = None,
    joint: str | int = "right_wrist",
    t_max_diff: float = EVO_T_MAX_DIFF,
    t_offset: float = EVO_T_OFFSET,
    align: str = "none",
    gt: Any = None,
    t0_ns: int | None = None,
    person_id: int | None = None,
    outputs: Sequence[PerceptionOutput] | None = None,
    t_release_s: float | None = None,
    mocap_max_gap_s: float = 0.1,
) -> dict[str, Any]:
    """§IV-B figures of a recording as a JSON-able dict.

    ``tracks['wrist']`` is the reference (the fixture marker, offset included in the
    error); ``tracks['projectile']`` (or ``'ball'``) enables the prediction error; ``gt``
    (mapping or object with ``t_release_s`` or ``t_release_ns``) or ``t_release_s`` enables
    the release-time error. Pass ``outputs`` to reuse a PAPT pass.
    """
    cfg = _perception_config(config)
    if t0_ns is None:
        t0_ns = int(frames[0].stamp_ns) if frames else 0
    if outputs is None:
        outputs = run_papt(frames, cfg, t0_ns)
    ref = tracks.get("wrist")
    if ref is None or len(ref) == 0:
        raise MissingRoleError("no mocap wrist marker track ('wrist'): cannot score tracking")
    est = joint_track(outputs, joint, person_id)

    t_ref = _rel_s(ref.t_ns, t0_ns)
    v_ref = reference_velocity(t_ref, ref.p, mocap_max_gap_s)
    result: dict[str, Any] = {"joint": joint, "person_id": est.person_id, "estimates": len(est)}
    if len(est):
        t_est = _rel_s(est.t_ns, t0_ns)
        err = tracking_errors(t_ref, ref.p, t_est, est.p, v_ref, est.v, t_max_diff, t_offset,
                              align)
        result.update(err)
        raw = tracking_errors(t_ref, ref.p, t_est, est.p_raw, None, None, t_max_diff, t_offset,
                              align)
        result["position_raw"] = raw["position"]
        # the centred estimate: the spline's velocity at the middle of its window, scored at
        # that instant (the predictor uses the newest instant, ``velocity`` above)
        if est.t_mid_ns is not None and est.v_mid is not None:
            t_mid = _rel_s(est.t_mid_ns, t0_ns)
            order = np.argsort(t_mid, kind="stable")
            try:
                cen = tracking_errors(t_ref, ref.p, t_mid[order], est.p[order], v_ref,
                                      est.v_mid[order], t_max_diff, t_offset, "none")
                result["velocity_centred"] = cen.get("velocity")
            except MetricsError:
                result["velocity_centred"] = None
    else:
        result.update({"pairs": 0, "position": None, "velocity": None,
                       "settings": {"t_max_diff": t_max_diff, "t_offset": t_offset,
                                    "align": align}})
    result["settings"]["reference_velocity"] = REFERENCE_VELOCITY_RULE
    result["settings"]["spline_window_n"] = cfg.spline_window_n
    result["settings"]["spline_smoothing"] = cfg.spline_smoothing

    skipped: dict[str, int] = {}
    rejected: dict[str, int] = {}
    for o in outputs:
        if o.skipped:
            skipped[o.skipped] = skipped.get(o.skipped, 0) + 1
        for k, v in o.rejected.items():
            rejected[k] = rejected.get(k, 0) + v
    result["frames"] = {"total": len(outputs), "used": len(outputs) - sum(skipped.values()),
                        "skipped": skipped, "joint_rejected": rejected}

    cam, cen, ok, t3d = [], [], [], []
    for o in outputs:
        for ps in o.persons:
            if o.camera_p is None:
                continue
            has = bool(ps.valid.any())
            cam.append(o.camera_p)
            cen.append(np.nanmean(ps.joints, axis=0) if has else np.zeros(3))
            ok.append(has)
            if has:
                t3d.append(o.t)
    rng = detection_range(np.array(cam).reshape(-1, 3), np.array(cen).reshape(-1, 3),
                          np.array(ok, bool))
    result["detection"] = {"range_m": rng, "first_3d_keypoint_s": min(t3d) if t3d else None}

    used = [o for o in outputs if not o.skipped]
    result["latency_ms"] = latency_summary(
        [dict(o.timings_ms, total=sum(o.timings_ms.values())) for o in used])

    cands = [c for o in outputs for c in o.candidates]
    jidx = _joint_index(joint)
    result["candidates"] = {"n": len(cands),
                            "first_created_s": min((c.created_s for c in cands), default=None)}
    t_rel = t_release_s if t_release_s is not None else _gt_release_s(gt, t0_ns)
    if t_rel is not None:
        result["release"] = release_time_error(cands, t_rel, est.person_id, jidx)
    proj = next((tracks[k] for k in PROJECTILE_TRACKS if k in tracks and len(tracks[k])), None)
    if proj is not None and cands:
        result["prediction"] = prediction_error_after_release(
            cands, _rel_s(proj.t_ns, t0_ns), proj.p, (0.1, 0.2, 0.3), t_rel, cfg.gravity,
            mocap_max_gap_s, est.person_id, jidx)
    return result
