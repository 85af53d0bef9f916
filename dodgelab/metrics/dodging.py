"""Scoring a dodge (§IV-C): d_min between the simulated UAV and the real projectile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dodgelab.detlinalg import norm3


@dataclass(frozen=True)
class DodgeScore:
    """``d_min`` (m), when it happened (s), and success = d_min ≥ the collision distance."""

    d_min_m: float | None
    t_closest_s: float | None
    success: bool | None
    available: bool
    reason: str = ""
    track_gap_s: float | None = None  # longest sample interval of either track at t_closest
    gap_flagged: bool = False  # track_gap_s above the allowed gap: d_min bridges a dropout


def interp_rows(tt: np.ndarray, T: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Linear interpolation of the (N, 3) samples ``P`` at stamps ``T`` to times ``tt``."""
    return np.stack([np.interp(tt, T, P[:, k]) for k in range(3)], axis=-1)


def uav_projectile_distance(uav_t: np.ndarray, uav_p: np.ndarray, proj_t: np.ndarray,
                            proj_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance at the projectile's (mocap-rate) stamps, UAV interpolated linearly.

    Only projectile samples inside the UAV track's span count. Returns (t, d).
    """
    if len(proj_t) == 0 or len(uav_t) < 2:
        return np.zeros(0), np.zeros(0)
    inside = (proj_t >= uav_t[0]) & (proj_t <= uav_t[-1])
    t = proj_t[inside]
    return t, np.linalg.norm(interp_rows(t, uav_t, uav_p) - proj_p[inside], axis=1)


def closest_approach(uav_t: np.ndarray, uav_p: np.ndarray, proj_t: np.ndarray,
                     proj_p: np.ndarray) -> tuple[float, float]:
    """Exact minimum distance between two piecewise-linear tracks over their common span.

    Both tracks are resampled on the union of their stamps (each is linear between its
    own samples, so on every union interval the separation is linear in time) and the
    minimum of ‖d0 + (d1 − d0)s‖ over s ∈ [0, 1] is taken in closed form per interval.
    Returns ``(d_min, t_at_d_min)``.
    """
    lo = max(uav_t[0], proj_t[0])
    hi = min(uav_t[-1], proj_t[-1])
    if hi < lo:
        raise ValueError("tracks do not overlap in time")
    ts = np.union1d(uav_t[(uav_t >= lo) & (uav_t <= hi)],
                    proj_t[(proj_t >= lo) & (proj_t <= hi)])
    ts = np.union1d(ts, [lo, hi])
    d = interp_rows(ts, uav_t, uav_p) - interp_rows(ts, proj_t, proj_p)
    if len(ts) == 1:
        return norm3(d[0]), float(ts[0])
    d0, e = d[:-1], d[1:] - d[:-1]
    ee = np.einsum("ij,ij->i", e, e)
    s = np.where(ee > 0, -np.einsum("ij,ij->i", d0, e) / np.where(ee > 0, ee, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    dist = np.linalg.norm(d0 + e * s[:, None], axis=1)
    i = int(np.argmin(dist))
    return float(dist[i]), float(ts[i] + s[i] * (ts[i + 1] - ts[i]))


def gap_at(ts: np.ndarray, t: float) -> float:
    """Length of the sampling interval of the sorted stamps ``ts`` that holds ``t`` (at a
    sample: the longer of its two intervals); 0 for fewer than two stamps or outside."""
    n = len(ts)
    if n < 2 or t < ts[0] or t > ts[-1]:
        return 0.0
    i = int(np.searchsorted(ts, t, side="right"))  # ts[i-1] <= t < ts[i] (i = n at the end)
    after = float(ts[i] - ts[i - 1]) if i < n else 0.0
    before = float(ts[i - 1] - ts[i - 2]) if ts[i - 1] == t and i >= 2 else 0.0
    return max(after, before)


def score(uav_t: np.ndarray, uav_p: np.ndarray, proj_t: np.ndarray, proj_p: np.ndarray,
          collision_distance_m: float, max_gap_s: float = float("inf")) -> DodgeScore:
    """d_min over the whole flight and success = d_min ≥ ``collision_distance_m`` (0.4 m).

    d_min is exact for the two piecewise-linear tracks; where either track has a sampling
    gap longer than ``max_gap_s`` at the closest approach (a mocap dropout), the score is
    kept but flagged (``gap_flagged``, with the gap in ``reason``): between samples the
    real path is unknown."""
    if len(proj_t) < 2:
        return DodgeScore(None, None, None, False,
                          "no projectile track (mocap ball or ground truth) in this log")
    if len(uav_t) < 2 or proj_t[-1] < uav_t[0] or proj_t[0] > uav_t[-1]:
        return DodgeScore(None, None, None, False, "UAV and projectile tracks do not overlap")
    d, t = closest_approach(uav_t, uav_p, proj_t, proj_p)
    g_proj, g_uav = gap_at(proj_t, t), gap_at(uav_t, t)
    gap = max(g_proj, g_uav)
    flagged = bool(gap > max_gap_s)
    reason = ""
    if flagged:
        which = "projectile" if g_proj >= g_uav else "UAV"
        reason = (f"d_min bridges a {gap:.3f} s gap in the {which} track at the closest "
                  f"approach (more than scoring.max_track_gap_s = {max_gap_s:g} s)")
    return DodgeScore(d, t, bool(d >= collision_distance_m), True, reason, gap, flagged)
