"""Tracking metrics against mocap (§IV-B), with evo's conventions (pure functions over arrays).

- :func:`associate` is evo's ``sync.associate_trajectories`` rule (evo 1.38): the shorter
  stamp list is matched against the longer one, each stamp to the nearest stamp of the
  other with ``offset`` added to the estimate's stamps, kept when ``|dt| <= max_diff``;
  no interpolation, no one-to-one constraint. Defaults ``max_diff=0.01 s``, ``offset=0``
  and no alignment are evo_ape's.
- :func:`umeyama` is evo's ``geometry.umeyama_alignment`` (estimate onto reference).
- Errors are point distances ``|p_est - p_ref|`` (evo's ``trans_part``); RMSE =
  sqrt(mean(e^2)).
- Reference velocity (:func:`reference_velocity`): the three-point central difference of
  the marker positions, second-order accurate on non-uniform stamps; one-sided at the
  ends and next to dropouts longer than ``max_gap_s``. At 120 Hz with 0.3 mm marker noise
  it adds about 0.025 m/s of noise, a sixth of the paper's 0.154 m/s velocity RMSE.

The wrist marker sits on a fixture a few cm from the joint; that offset is part of the
error measured (as in the paper) and is not subtracted.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from dodgelab.errors import DodgelabError
from dodgelab.types import ReleaseCandidate

EVO_T_MAX_DIFF = 0.01  # evo_ape --t_max_diff default (s)
EVO_T_OFFSET = 0.0  # evo_ape --t_offset default (s)
ALIGN_MODES = ("none", "se3")


class MetricsError(DodgelabError):
    """Metrics cannot be computed from the given data (e.g. no matching stamps)."""

    exit_code = 7  # data inconsistent (errors.py table)


# ------------------------------------------------------------------------ association


def _matching_indices(
    s1: np.ndarray, s2: np.ndarray, max_diff: float, offset_2: float
) -> tuple[np.ndarray, np.ndarray]:
    """evo ``sync.matching_time_indices``: nearest of ``s2 + offset_2`` for each of ``s1``."""
    s2 = np.asarray(s2, float) + offset_2
    s1 = np.asarray(s1, float)
    if s1.size == 0 or s2.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    if not np.all(np.diff(s2) >= 0):  # evo's linear fallback: argmin (first minimum)
        i1, i2 = [], []
        for i, s in enumerate(s1):
            d = np.abs(s2 - s)
            j = int(np.argmin(d))
            if d[j] <= max_diff:
                i1.append(i)
                i2.append(j)
        return np.asarray(i1, int), np.asarray(i2, int)
    inrange = (s1 >= s2[0] - max_diff) & (s1 <= s2[-1] + max_diff)
    idx = np.minimum(np.searchsorted(s2, s1, side="right"), len(s2) - 1)
    diff_ub = s2[idx] - s1
    diff_lb = np.where(idx > 0, s1 - s2[np.maximum(idx - 1, 0)], np.inf)
    up = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    lo = ~up & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    keep = inrange & (up | lo)
    best = np.where(up, idx, idx - 1)
    return np.nonzero(keep)[0], best[keep]


def associate(
    t_ref: np.ndarray,
    t_est: np.ndarray,
    max_diff: float = EVO_T_MAX_DIFF,
    offset: float = EVO_T_OFFSET,
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_ref, i_est)`` of matched stamps (seconds), evo's rule (module doc).

    ``offset`` is added to the estimate's stamps (evo ``--t_offset``). Pairs come in the
    order of the shorter list; with equal lengths the estimate is the shorter one (evo).
    """
    t_ref, t_est = np.asarray(t_ref, float), np.asarray(t_est, float)
    if len(t_est) > len(t_ref):  # est longer: match ref against est + offset
        i_ref, i_est = _matching_indices(t_ref, t_est, max_diff, offset)
    else:  # ref longer or equal: match est against ref - offset
        i_est, i_ref = _matching_indices(t_est, t_ref, max_diff, -offset)
    return i_ref, i_est


# -------------------------------------------------------------------------- alignment


def umeyama(
    x: np.ndarray, y: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``R, t, c`` with ``y ~ c R x + t`` for point rows ``x, y`` (n, 3).

    Umeyama (1991) as evo implements it: centred covariance ``cov = (y-ȳ)(x-x̄)^T / n``,
    ``U D V^T = svd(cov)``, ``S = diag(1, 1, -1)`` when ``det U det V < 0``.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[0] < 3:
        raise MetricsError("SE(3) alignment needs at least 3 matched point pairs")
    n, m = x.shape
    mx, my = x.mean(axis=0), y.mean(axis=0)
    sigma_x = np.sum((x - mx) ** 2) / n
    cov = (y - my).T @ (x - mx) / n
    U, dsv, Vt = np.linalg.svd(cov)
    if np.count_nonzero(dsv > np.finfo(float).eps) < m - 1:
        raise MetricsError("degenerate point set (collinear): SE(3) alignment impossible")
    S = np.eye(m)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0.0:
        S[m - 1, m - 1] = -1.0
    R = U @ S @ Vt
    c = float(np.trace(np.diag(dsv) @ S) / sigma_x) if with_scale else 1.0
    t = my - c * R @ mx
    return R, t, c


# ------------------------------------------------------------------------ velocities


def reference_velocity(t_s: np.ndarray, p: np.ndarray, max_gap_s: float = 0.1) -> np.ndarray:
    """Velocity (n, 3) of a marker track by three-point central differences (module doc).

    ``v_i = [h1^2 p_{i+1} - h2^2 p_{i-1} + (h2^2 - h1^2) p_i] / (h1 h2 (h1 + h2))`` with
    ``h1 = t_i - t_{i-1}``, ``h2 = t_{i+1} - t_i``; a neighbour more than ``max_gap_s``
    away is not used (one-sided difference; NaN for an isolated sample).
    """
    t = np.asarray(t_s, float)
    p = np.asarray(p, float)
    n = len(t)
    v = np.full((n, 3), np.nan)
    if n < 2:
        return v
    h = np.diff(t)
    ok = (h > 0) & (h <= max_gap_s)
    has_l = np.r_[False, ok]
    has_r = np.r_[ok, False]
    dp = np.diff(p, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        fwd = np.vstack([dp / h[:, None], np.full((1, 3), np.nan)])  # (p_{i+1}-p_i)/h2
        bwd = np.vstack([np.full((1, 3), np.nan), dp / h[:, None]])  # (p_i-p_{i-1})/h1
        h1 = np.r_[np.nan, h][:, None]
        h2 = np.r_[h, np.nan][:, None]
        # weighted form of the three-point formula: (h1 * fwd + h2 * bwd) / (h1 + h2)
        cen = (h1 * fwd + h2 * bwd) / (h1 + h2)
    both = has_l & has_r
    v[both] = cen[both]
    v[has_r & ~has_l] = fwd[has_r & ~has_l]
    v[has_l & ~has_r] = bwd[has_l & ~has_r]
    return v


# ---------------------------------------------------------------------------- errors


def _error_stats(e_vec: np.ndarray) -> dict[str, object]:
    e = np.linalg.norm(e_vec, axis=1)
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "max": float(e.max()),
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "mean_xyz": [float(x) for x in e_vec.mean(axis=0)],
        "rmse_xyz": [float(x) for x in np.sqrt(np.mean(e_vec**2, axis=0))],
    }


def tracking_errors(
    t_ref: np.ndarray,
    p_ref: np.ndarray,
    t_est: np.ndarray,
    p_est: np.ndarray,
    v_ref: np.ndarray | None = None,
    v_est: np.ndarray | None = None,
    max_diff: float = EVO_T_MAX_DIFF,
    offset: float = EVO_T_OFFSET,
    align: str = "none",
) -> dict[str, object]:
    """Position (and velocity) errors of an estimated point track against a reference.

    Stamps in seconds. Returns ``{position: {rmse_m, max_m, mean_m, median_m, mean_xyz_m,
    rmse_xyz_m}, velocity: {rmse_mps, max_mps, mean_mps, mean_xyz_mps, rmse_xyz_mps, pairs}
    (when both velocities are given), pairs, settings: {t_max_diff, t_offset, align},
    alignment: {R, t} (se3)}``. ``mean_xyz`` is the signed mean of ``est - ref`` per axis.
    Velocity pairs skip NaN velocities (e.g. at mocap dropouts).
    """
    if align not in ALIGN_MODES:
        raise MetricsError(f"align must be one of {ALIGN_MODES}, not {align!r}")
    i_ref, i_est = associate(t_ref, t_est, max_diff, offset)
    if len(i_ref) == 0:
        raise MetricsError(
            f"no matching stamps between estimate and reference with t_max_diff {max_diff} s "
            f"and t_offset {offset} s; check the clocks or pass --t-offset")
    pr = np.asarray(p_ref, float)[i_ref]
    pe = np.asarray(p_est, float)[i_est]
    out: dict[str, object] = {
        "pairs": int(len(i_ref)),
        "settings": {"t_max_diff": float(max_diff), "t_offset": float(offset), "align": align},
    }
    R = np.eye(3)
    if align == "se3":
        R, t, _ = umeyama(pe, pr)
        pe = pe @ R.T + t
        out["alignment"] = {"R": R.tolist(), "t": t.tolist()}
    st = _error_stats(pe - pr)
    out["position"] = {f"{k}_m": v for k, v in st.items()}
    if v_ref is not None and v_est is not None:
        vr = np.asarray(v_ref, float)[i_ref]
        ve = np.asarray(v_est, float)[i_est] @ R.T
        ok = np.isfinite(vr).all(axis=1) & np.isfinite(ve).all(axis=1)
        if ok.any():
            vs = _error_stats(ve[ok] - vr[ok])
            out["velocity"] = {f"{k}_mps": v for k, v in vs.items()} | {"pairs": int(ok.sum())}
    return out


# ---------------------------------------------------------------- perception figures


def detection_range(
    cam_p: np.ndarray, person_p: np.ndarray, valid: np.ndarray
) -> float | None:
    """Farthest camera-to-person distance (m) at which 3D keypoints exist (§IV-B-2).

    ``cam_p, person_p`` (F, 3): camera position and the centroid of a person's valid 3D
    joints per (frame, person) row; ``valid`` (F,) whether that row had any. None if none.
    """
    valid = np.asarray(valid, bool)
    if not valid.any():
        return None
    d = np.linalg.norm(np.asarray(person_p, float)[valid] - np.asarray(cam_p, float)[valid], axis=1)
    return float(d.max())


def _relevant(
    candidates: Iterable[ReleaseCandidate], person_id: int | None, joint: int | None
) -> list[ReleaseCandidate]:
    return [c for c in candidates
            if (person_id is None or c.person_id == person_id)
            and (joint is None or c.joint == joint)]


def release_time_error(
    candidates: Sequence[ReleaseCandidate],
    t_release_true: float,
    person_id: int | None = None,
    joint: int | None = None,
) -> dict[str, float | int] | None:
    """Release-time figures (s, trial-relative) of the candidates against the true release.

    ``first_error_s``: t_L of the first candidate produced minus the truth; ``nearest_error_s``:
    the closest t_L of any candidate minus the truth; ``lead_s``: truth minus the creation
    time of the first candidate (> 0: the throw was seen before the release).
    """
    cs = _relevant(candidates, person_id, joint)
    if not cs:
        return None
    first = min(cs, key=lambda c: (c.created_s, c.t_release_s))
    tl = np.array([c.t_release_s for c in cs])
    k = int(np.argmin(np.abs(tl - t_release_true)))
    return {
        "first_error_s": float(first.t_release_s - t_release_true),
        "nearest_error_s": float(tl[k] - t_release_true),
        "lead_s": float(t_release_true - first.created_s),
        "first_created_s": float(first.created_s),
        "n_candidates": len(cs),
    }


def prediction_error_after_release(
    candidates: Sequence[ReleaseCandidate],
    projectile_t_s: np.ndarray,
    projectile_p: np.ndarray,
    horizons_s: Sequence[float] = (0.1, 0.2, 0.3),
    t_release_s: float | None = None,
    g: float = 9.81,
    max_gap_s: float = 0.1,
    person_id: int | None = None,
    joint: int | None = None,
) -> dict[str, object] | None:
    """Eq. 2 prediction error ``horizons_s`` after release against the mocap projectile.

    The candidate used is the one whose t_L is nearest ``t_release_s`` (the true release;
    ties: the latest created), else the latest created. Its prediction at ``t_L + h`` is
    compared with the projectile track linearly interpolated at ``t_release + h``
    (``t_L + h`` without a truth); NaN where the track does not cover that instant.
    """
    from dodgelab.perception.papt import predict  # local: metrics stay importable alone

    cs = _relevant(candidates, person_id, joint)
    if not cs:
        return None
    if t_release_s is not None:
        c = min(cs, key=lambda c: (abs(c.t_release_s - t_release_s), -c.created_s))
        t_ref0 = t_release_s
    else:
        c = max(cs, key=lambda c: (c.created_s, c.t_release_s))
        t_ref0 = c.t_release_s
    tp = np.asarray(projectile_t_s, float)
    pp = np.asarray(projectile_p, float)
    errs = {}
    for h in horizons_s:
        truth = _interp_track(tp, pp, t_ref0 + h, max_gap_s)
        est = predict(c.p0, c.v0, h, g)
        errs[f"{h:g}"] = float(np.linalg.norm(est - truth)) if np.isfinite(truth).all() else None
    return {"error_m": errs, "t_release_used_s": float(c.t_release_s),
            "created_s": float(c.created_s)}


def _interp_track(t: np.ndarray, p: np.ndarray, tq: float, max_gap_s: float) -> np.ndarray:
    if len(t) == 0 or tq < t[0] or tq > t[-1]:
        return np.full(3, np.nan)
    j = int(np.searchsorted(t, tq, side="right"))
    if j >= len(t):
        return p[-1].copy()
    if j == 0 or t[j] - t[j - 1] > max_gap_s:
        return p[j].copy() if t[j] == tq else np.full(3, np.nan)
    w = (tq - t[j - 1]) / (t[j] - t[j - 1])
    return (1 - w) * p[j - 1] + w * p[j]


def latency_summary(
    timings: Iterable[Mapping[str, float]], percentiles: Sequence[int] = (50, 95)
) -> dict[str, dict[str, float]]:
    """Per-stage ``{stage: {p50, p95, max, n}}`` (ms) over per-frame timing dicts."""
    per: dict[str, list[float]] = {}
    for tm in timings:
        for k, v in tm.items():
            per.setdefault(k, []).append(float(v))
    out = {}
    for k, vals in per.items():
        a = np.asarray(vals)
        row = {f"p{q}": float(np.percentile(a, q)) for q in percentiles}
        row["max"] = float(a.max())
        row["n"] = int(a.size)
        out[k] = row
    return out
