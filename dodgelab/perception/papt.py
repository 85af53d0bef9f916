"""PAPT: pose-aware projectile trajectory prediction (§III-A).

Per frame: 2D keypoints -> robust window depth -> world points (eq. 1) -> per tracked
wrist a cubic smoothing spline per axis over the last N valid frames (§III-A-2) ->
release candidates t_L (||a|| > theta_a and a.v > 0) on a fine time grid -> ballistic
prediction (eq. 2) and survival time T_s.

The smoothing spline itself is in :mod:`dodgelab.perception.spline`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dodgelab.config import PerceptionConfig
from dodgelab.detlinalg import norm3
from dodgelab.perception.depth import (
    LOW_SCORE,
    REASON_NAMES,
    DepthResult,
    DepthTemporalGate,
    back_project,
    window_depth,
)
from dodgelab.perception.spline import SmoothingSpline
from dodgelab.threat.ballistic import predict as predict
from dodgelab.threat.ballistic import predict_velocity as predict_velocity
from dodgelab.threat.ballistic import survival_time
from dodgelab.types import LEFT_WRIST, RIGHT_WRIST, Keypoints2D, ReleaseCandidate, RgbdFrame

N_JOINTS = 17
TRACKED_JOINTS: tuple[int, ...] = (LEFT_WRIST, RIGHT_WRIST)
STAGES: tuple[str, ...] = ("depth", "lift", "spline", "candidates")


# ------------------------------------------------------------------------- outputs


@dataclass
class JointKinematics:
    """Spline state of one tracked joint at ``t`` (s): world position, velocity, acceleration."""

    person_id: int
    joint: int
    t: float
    p: np.ndarray  # (3,)
    v: np.ndarray  # (3,)
    a: np.ndarray  # (3,)
    n_points: int
    p_raw: np.ndarray  # (3,) this frame's lifted point (eq. 1), before smoothing
    t_mid: float = math.nan  # centre of the spline window (s)
    v_mid: np.ndarray | None = None  # (3,) the spline velocity there (a centred estimate)


@dataclass
class Person3D:
    """One person's lifted joints: ``joints`` (17, 3) world (NaN where ``~valid``)."""

    person_id: int
    joints: np.ndarray
    valid: np.ndarray
    depth_m: np.ndarray  # (17,) window depth, NaN when rejected
    reason: np.ndarray  # (17,) int8 codes of dodgelab.perception.depth.REASON_NAMES
    wrists: dict[int, JointKinematics] = field(default_factory=dict)


@dataclass
class PerceptionOutput:
    """What PAPT produced for one frame (consumed by threat, planning, replay, metrics)."""

    stamp_ns: int
    t: float  # s relative to t0
    persons: list[Person3D]
    candidates: list[ReleaseCandidate]  # new at this step (created_s == t)
    timings_ms: dict[str, float]
    skipped: str | None = None  # why the frame was unusable, else None
    rejected: dict[str, int] = field(default_factory=dict)  # tracked-joint rejections by reason
    camera_p: np.ndarray | None = None  # (3,) camera position in the world, when posed

    def joint(self, joint: int, person_id: int | None = None) -> JointKinematics | None:
        """Kinematics of ``joint`` for ``person_id`` (or the first person that has it)."""
        for ps in self.persons:
            if (person_id is None or ps.person_id == person_id) and joint in ps.wrists:
                return ps.wrists[joint]
        return None


# --------------------------------------------------------------------------- tracker


class _Track:
    """History of one person: depth gate for all joints, last N points per tracked joint."""

    def __init__(self, cfg: PerceptionConfig):
        self.gate = DepthTemporalGate(N_JOINTS, cfg.depth_temporal_max_jump_m,
                                      cfg.depth_temporal_max_rejects, cfg.track_max_gap_s,
                                      cfg.depth_temporal_rate_mps)
        self.t_hist: dict[int, list[float]] = {j: [] for j in TRACKED_JOINTS}
        self.p_hist: dict[int, list[np.ndarray]] = {j: [] for j in TRACKED_JOINTS}
        self.last_seen = -math.inf
        self.last_pt: dict[int, tuple[float, np.ndarray]] = {}  # last accepted (t, p)
        self.last_kin: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}  # spline (t, p, v)
        self.n_gated: dict[int, int] = dict.fromkeys(TRACKED_JOINTS, 0)

    def predict(self, joint: int, t: float, max_age_s: float) -> np.ndarray | None:
        """Where the joint should be at ``t``: the newest spline state moved on by its
        velocity, else the last accepted point; None without a recent one."""
        last = self.last_pt.get(joint)
        if last is None or not 0.0 < t - last[0] <= max_age_s:
            return None
        kin = self.last_kin.get(joint)
        if kin is not None and kin[0] == last[0]:
            return kin[1] + kin[2] * (t - kin[0])
        return last[1]

    def consistent(self, joint: int, t: float, p: np.ndarray, cfg: PerceptionConfig) -> bool:
        """3D gate, the 3D twin of the paper's temporal depth check (§III-A-1).

        A lifted point farther than ``gate_floor_m + gate_speed_mps·dt`` from the joint's
        last accepted point cannot be the same hand (no hand is that fast): it is a
        background depth or a wrong keypoint. The bound is on position only, so the fastest
        throw passes. After ``depth_temporal_max_rejects`` rejections in a row the history
        restarts (the joint really is elsewhere).
        """
        last = self.last_pt.get(joint)
        if last is not None:
            dt = t - last[0]
            if 0.0 < dt <= cfg.track_max_gap_s and norm3(p - last[1]) > \
                    cfg.gate_floor_m + cfg.gate_speed_mps * dt:
                self.n_gated[joint] += 1
                if self.n_gated[joint] <= cfg.depth_temporal_max_rejects:
                    return False
                self.t_hist[joint].clear()
                self.p_hist[joint].clear()
        self.n_gated[joint] = 0
        self.last_pt[joint] = (t, p.copy())
        return True

    def push(self, joint: int, t: float, p: np.ndarray, n_max: int, max_gap: float) -> None:
        th, ph = self.t_hist[joint], self.p_hist[joint]
        if th and (t - th[-1] > max_gap or t <= th[-1]):
            th.clear()
            ph.clear()
        th.append(t)
        ph.append(p)
        if len(th) > n_max:
            del th[0], ph[0]

    def other_hand(self, joint: int, t: float, p: np.ndarray, valid: np.ndarray,
                   cfg: PerceptionConfig) -> bool:
        """Whether ``joint``'s lifted point ``p`` is the other wrist's: that wrist unseen
        this frame, ``p`` more than ``gate_floor_m`` from where the joint's own track
        predicts it (:meth:`predict`) and less than ``other_hand_ratio`` (a half) as far
        from the other wrist's last point (both recent). The 2D detector swapped left and
        right while one of them was hidden, which :meth:`unswap` (both wrists seen) cannot
        tell; a throwing hand that sweeps past the other one stays near its own prediction."""
        lw, rw = TRACKED_JOINTS
        other = rw if joint == lw else lw
        if cfg.other_hand_ratio <= 0 or valid[other]:  # the usual frame: both wrists seen
            return False
        oth = self.last_pt.get(other)
        if oth is None or t - oth[0] > cfg.track_max_gap_s:
            return False
        own = self.predict(joint, t, cfg.track_max_gap_s)
        if own is None:
            return False
        d_own = norm3(p - own)
        return d_own > cfg.gate_floor_m and norm3(p - oth[1]) < cfg.other_hand_ratio * d_own

    def unswap(self, joints: np.ndarray, valid: np.ndarray) -> str | None:
        """Undo a left/right wrist confusion of the 2D detector (rare, but it throws the 3D
        track ~0.5 m): with both wrists lifted, swap them when that fits their last points
        far better (half the summed distance). (With one wrist lifted a swap cannot be told
        from a throwing hand sweeping past the other one, so it is left alone.) Updates
        ``joints`` in place; returns what it did, or None."""
        lw, rw = TRACKED_JOINTS
        if lw not in self.last_pt or rw not in self.last_pt:
            return None
        last = {lw: self.last_pt[lw][1], rw: self.last_pt[rw][1]}
        if valid[lw] and valid[rw]:
            keep = norm3(joints[lw] - last[lw]) + norm3(joints[rw] - last[rw])
            swap = norm3(joints[lw] - last[rw]) + norm3(joints[rw] - last[lw])
            if swap < 0.5 * keep:
                joints[[lw, rw]] = joints[[rw, lw]]
                return "lr_swap_fixed"
            return None
        return None


class Papt:
    """Stateful PAPT over a time-ordered frame stream (§III-A).

    ``Papt(config, t0_ns)``; call :meth:`step` once per frame in stamp order. Person
    identities come from ``Person2D.track_id``; people may enter and leave (a track unseen
    for ``track_max_gap_s`` is dropped).
    """

    def __init__(self, config: PerceptionConfig, t0_ns: int):
        self.cfg = config
        self.t0_ns = int(t0_ns)
        self.tracks: dict[int, _Track] = {}
        self.skip_counts: dict[str, int] = {}

    def _skip(self, out: PerceptionOutput, why: str) -> PerceptionOutput:
        out.skipped = why
        self.skip_counts[why] = self.skip_counts.get(why, 0) + 1
        return out

    def step(self, frame: RgbdFrame, keypoints: Keypoints2D | None) -> PerceptionOutput:
        """Process one frame with its 2D keypoints; never raises on missing data."""
        cfg = self.cfg
        t = (int(frame.stamp_ns) - self.t0_ns) * 1e-9
        timings = dict.fromkeys(STAGES, 0.0)
        out = PerceptionOutput(int(frame.stamp_ns), t, [], [], timings)
        self._expire(t)
        if keypoints is None:
            return self._skip(out, "no_keypoints")
        if frame.depth_m is None or frame.camera is None:
            return self._skip(out, "no_depth")
        if frame.T_world_cam is None:
            return self._skip(out, "no_pose")
        out.camera_p = np.asarray(frame.T_world_cam, float)[:3, 3].copy()
        persons = keypoints.persons
        if not persons:
            return self._skip(out, "no_persons")

        c0 = time.perf_counter()
        uv = np.concatenate([np.asarray(p.uv, float).reshape(N_JOINTS, 2) for p in persons])
        score = np.concatenate([np.asarray(p.score, float).reshape(N_JOINTS) for p in persons])
        hint = self._depth_hint(persons, t, frame.T_world_cam) \
            if cfg.depth_layer_gap_m > 0 else None
        res = window_depth(frame.depth_m, uv, cfg.depth_window_px, cfg.depth_mad_k,
                           cfg.depth_min_valid_fraction, cfg.depth_min_m, cfg.depth_max_m,
                           cfg.depth_mad_floor_m, cfg.depth_near_gap_m,
                           cfg.depth_near_min_fraction, cfg.depth_layer_gap_m, hint)
        low = score < cfg.keypoint_min_score
        res.valid &= ~low
        res.reason[low] = LOW_SCORE
        res.d[low] = np.nan
        c1 = time.perf_counter()
        P = back_project(uv[:, 0], uv[:, 1], np.nan_to_num(res.d), frame.camera.K,
                         frame.T_world_cam)
        c2 = time.perf_counter()
        timings["depth"] = (c1 - c0) * 1e3
        timings["lift"] = (c2 - c1) * 1e3

        n_ok = 0
        seen: set[int] = set()
        for i, p2 in enumerate(persons):
            if p2.track_id in seen:  # a duplicated id would corrupt its track: keep the first
                out.rejected["duplicate_track_id"] = out.rejected.get("duplicate_track_id", 0) + 1
                continue
            seen.add(p2.track_id)
            sl = slice(i * N_JOINTS, (i + 1) * N_JOINTS)
            tr = self.tracks.get(p2.track_id)
            if tr is None:
                tr = self.tracks[p2.track_id] = _Track(cfg)
            tr.last_seen = t
            g0 = time.perf_counter()
            Pp = P[sl].copy()
            d, valid, reason = res.d[sl].copy(), res.valid[sl].copy(), res.reason[sl].copy()
            # undo a detector L/R swap first, so the depth gate sees each hand's own depth
            fix = tr.unswap(Pp, valid)
            if fix:
                w = list(TRACKED_JOINTS)
                d[w], reason[w] = d[w[::-1]], reason[w[::-1]]
                out.rejected[fix] = out.rejected.get(fix, 0) + 1
            r = tr.gate.apply(t, DepthResult(d, valid, reason))
            joints = np.where(r.valid[:, None], Pp, np.nan)
            ps = Person3D(p2.track_id, joints, r.valid, r.d, r.reason)
            out.persons.append(ps)
            timings["depth"] += (time.perf_counter() - g0) * 1e3
            js = []
            for j in TRACKED_JOINTS:
                if r.valid[j] and tr.other_hand(j, t, joints[j], r.valid, cfg):
                    out.rejected["other_hand"] = out.rejected.get("other_hand", 0) + 1
                elif r.valid[j] and not tr.consistent(j, t, joints[j], cfg):
                    out.rejected["spatial_jump"] = out.rejected.get("spatial_jump", 0) + 1
                elif r.valid[j]:
                    js.append(j)
                else:
                    name = REASON_NAMES[int(r.reason[j])]
                    out.rejected[name] = out.rejected.get(name, 0) + 1
            if js:
                n_ok += len(js)
                self._update_joints(out, tr, ps, js, t)
        if n_ok == 0:
            return self._skip(out, "no_valid_wrist")
        return out

    def _depth_hint(self, persons: list, t: float, T_world_cam: np.ndarray) -> np.ndarray:
        """Optical depth (M,) at which each tracked joint's track predicts it this frame
        (NaN elsewhere), for the window's choice between two layers."""
        hint = np.full(len(persons) * N_JOINTS, np.nan)
        T = np.asarray(T_world_cam, float)
        zx, zy, zz = T[:3, 2].tolist()  # the optical axis in the world
        c = T[:3, 3]
        for i, p2 in enumerate(persons):
            tr = self.tracks.get(p2.track_id)
            if tr is None:
                continue
            for j in TRACKED_JOINTS:
                p = tr.predict(j, t, self.cfg.track_max_gap_s)
                if p is not None:
                    dx, dy, dz = (p - c).tolist()  # plain floats: no BLAS dot
                    hint[i * N_JOINTS + j] = zx * dx + zy * dy + zz * dz
        return hint

    def _update_joints(self, out: PerceptionOutput, tr: _Track, ps: Person3D, js: list[int],
                       t: float) -> None:
        """Push this frame's points, refit the splines, emit candidates (§III-A-2, eq. 2)."""
        cfg = self.cfg
        for j in js:
            tr.push(j, t, ps.joints[j], cfg.spline_window_n, cfg.track_max_gap_s)
        # joints seen in the same frames share one fit (columns are independent)
        groups = ([js] if len(js) == 2 and tr.t_hist[js[0]] == tr.t_hist[js[1]]
                  else [[j] for j in js])
        n_min = max(cfg.spline_min_n, 4)
        dt = cfg.candidate_grid_ms * 1e-3
        for grp in groups:
            th = tr.t_hist[grp[0]]
            n = len(th)
            if n < n_min:
                continue
            s1 = time.perf_counter()
            tk = np.asarray(th)
            Y = np.concatenate([np.asarray(tr.p_hist[j]) for j in grp], axis=1)
            S = cfg.spline_smoothing * n * cfg.spline_sigma_m**2
            spl = SmoothingSpline.fit(tk, Y, S, cfg.spline_penalty)
            # t_L grid: absolute multiples of the step (successive frames revisit the same
            # instants) over the recent part of the window, plus the frame time itself.
            t_lo = max(tk[0], t - cfg.candidate_recent_s)
            grid = np.arange(math.ceil(t_lo / dt - 1e-9), math.floor(t / dt + 1e-9) + 1) * dt
            tg = np.append(grid[grid < t - 1e-9], t)
            t_mid = 0.5 * (tk[0] + tk[-1])
            kin = spl.kinematics(np.append(tg, t_mid))  # (3, G + 1, 3 * len(grp))
            v_mid_all = kin[1, -1]
            kin = kin[:, :-1]
            s2 = time.perf_counter()
            out.timings_ms["spline"] += (s2 - s1) * 1e3
            for k, j in enumerate(grp):
                pg, vg, ag = kin[:, :, 3 * k:3 * k + 3]
                tr.last_kin[j] = (t, pg[-1].copy(), vg[-1].copy())
                ps.wrists[j] = JointKinematics(ps.person_id, j, t, pg[-1], vg[-1], ag[-1], n,
                                               ps.joints[j], t_mid,
                                               v_mid_all[3 * k:3 * k + 3].copy())
                # release candidates: ||a|| > theta_a and a . v > 0 (§III-A-2)
                hit = ((ag * ag).sum(axis=1) > cfg.theta_a**2) & ((ag * vg).sum(axis=1) > 0)
                if not hit.any():
                    continue
                p0, v0 = pg[hit], cfg.velocity_gain * vg[hit]
                Ts = survival_time(p0, v0, cfg.floor_z_m, cfg.gravity, cfg.prediction_horizon_s)
                for tl, a, b, ts in zip(tg[hit].tolist(), p0, v0, Ts.tolist(), strict=True):
                    out.candidates.append(ReleaseCandidate(tl, a, b, ts, t, ps.person_id, j))
            out.timings_ms["candidates"] += (time.perf_counter() - s2) * 1e3

    def _expire(self, t: float) -> None:
        gone = [k for k, tr in self.tracks.items() if t - tr.last_seen > self.cfg.track_max_gap_s]
        for k in gone:
            del self.tracks[k]

