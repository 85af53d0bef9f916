"""Ivory-shaped uncertainty, surviving trajectories and the risk test (§III-B-1, eqs. 2–4, 7).

A release candidate released at t_l flies the ballistic path of eq. 2; at θ seconds
after release its possible positions are the ball of radius R(θ) = αθ² + βθ + γ
(eq. 3–4), for θ ∈ [0, T_s]. It *survives* at planning time t_p when
t_l < t_p < t_l + T_s (eq. 7). The UAV is at risk when it, or its planned trajectory,
comes within R(θ) + R_s of a surviving candidate at the matched time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from dodgelab.config import ThreatConfig
from dodgelab.threat.ballistic import predict, predict_velocity
from dodgelab.types import ReleaseCandidate


def radius(theta: np.ndarray, alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R(θ) = αθ² + βθ + γ (eq. 3, in Horner form); θ is time since release (s).

    The one writing of eq. 3: the compiled kernels inline the same Horner form and
    ``tests/test_ballistic.py`` checks them against it."""
    return (alpha * theta + beta) * theta + gamma


def radius_rate(theta: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """dR/dθ = 2αθ + β (derivative of eq. 3)."""
    return 2.0 * alpha * theta + beta


def ivory_radius(theta: np.ndarray, cfg: ThreatConfig) -> np.ndarray:
    """R(θ) of eq. 3 with the configured α, β, γ."""
    return radius(np.asarray(theta, dtype=float), cfg.alpha, cfg.beta, cfg.gamma)


def ivory_radius_rate(theta: np.ndarray, cfg: ThreatConfig) -> np.ndarray:
    """dR/dθ with the configured α, β."""
    return radius_rate(np.asarray(theta, dtype=float), cfg.alpha, cfg.beta)


def _finite3(x: object) -> bool:
    """Are the three numbers of a 3-vector finite? (TypeError/ValueError if it is not one.)"""
    if type(x) is np.ndarray and x.shape == (3,):
        a, b, c = x.tolist()
    else:
        a, b, c = np.asarray(x, float).reshape(3).tolist()
    return math.isfinite(a) and math.isfinite(b) and math.isfinite(c)


def is_finite_candidate(c: ReleaseCandidate) -> bool:
    """True when every number of the candidate is finite and T_s > 0."""
    try:
        return (_finite3(c.p0) and _finite3(c.v0) and math.isfinite(float(c.t_release_s))
                and math.isfinite(float(c.survival_s)) and math.isfinite(float(c.created_s))
                and float(c.survival_s) > 0.0)
    except (TypeError, ValueError):
        return False


def _candidate_arrays(cands: Sequence[ReleaseCandidate], vec: Callable[[object], object]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p0 (N, 3), v0 (N, 3), [t_l, T_s, created] (N, 3)) of ``cands``, each release
    vector passed through ``vec`` first (raises TypeError/ValueError on a malformed one)."""
    N = len(cands)
    p0 = np.array([vec(c.p0) for c in cands], dtype=float).reshape(N, 3)
    v0 = np.array([vec(c.v0) for c in cands], dtype=float).reshape(N, 3)
    sc = np.array([(c.t_release_s, c.survival_s, c.created_s) for c in cands],
                  dtype=float).reshape(N, 3)
    return p0, v0, sc


def _finite_rows(p0: np.ndarray, v0: np.ndarray, sc: np.ndarray) -> np.ndarray:
    """:func:`is_finite_candidate` of each row of :func:`_candidate_arrays`' arrays."""
    return (np.isfinite(p0).all(1) & np.isfinite(v0).all(1) & np.isfinite(sc).all(1)
            & (sc[:, 1] > 0.0))


def finite_candidates(cands: Sequence[ReleaseCandidate]) -> list[bool]:
    """:func:`is_finite_candidate` of each of ``cands``: all at once when every release
    state is a 3-vector of numbers, else one by one."""
    try:
        return _finite_rows(*_candidate_arrays(cands, lambda x: x)).tolist()
    except (TypeError, ValueError):
        return [is_finite_candidate(c) for c in cands]


def _in_window(candidates: Sequence[ReleaseCandidate], t_p: float) -> list[ReleaseCandidate]:
    """The candidates whose flight window holds t_p (t_l < t_p < t_l + T_s), by a plain
    comparison: a long list of landed candidates costs little. Malformed times are
    dropped (no finite candidate has them)."""
    out = []
    for c in candidates:
        try:
            tl = c.t_release_s
            if tl < t_p < tl + c.survival_s:
                out.append(c)
        except (TypeError, ValueError):
            continue
    return out


def surviving(candidates: Sequence[ReleaseCandidate], t_p: float,
              finite: Callable[[ReleaseCandidate], bool] = is_finite_candidate
              ) -> list[ReleaseCandidate]:
    """Candidates with t_l < t_p < t_l + T_s (eq. 7); non-finite ones are dropped
    (``finite``: :func:`is_finite_candidate`, or a caller's cache of it)."""
    return [c for c in _in_window(candidates, t_p) if finite(c)]


@dataclass(frozen=True)
class ThreatSet:
    """Surviving candidates at planning time ``t_p`` as arrays (L = number of threats).

    ``dt`` is Δt_{p,l} = t_p − t_l (eq. 8); ``p0``/``v0`` (L, 3) the release state;
    ``Ts`` (L,) the survival durations; ``alpha, beta, gamma`` the ivory coefficients
    actually used (zero for Ours-NoSpatial) and ``R_s`` the safety radius.
    """

    t_p: float
    dt: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    Ts: np.ndarray
    alpha: float
    beta: float
    gamma: float
    R_s: float
    gravity: float

    @property
    def L(self) -> int:
        """Number of threats."""
        return int(self.dt.shape[0])

    @cached_property
    def horizon(self) -> float:
        """Time after t_p until the last surviving candidate lands (0 without any)."""
        return float(np.max(self.Ts - self.dt)) if self.dt.size else 0.0

    @cached_property
    def first_landing(self) -> float:
        """Time after t_p until the first surviving candidate lands (0 without any)."""
        return float(np.min(self.Ts - self.dt)) if self.dt.size else 0.0

    @cached_property
    def p0T(self) -> np.ndarray:
        """Release positions as a contiguous (3, L) array."""
        return np.ascontiguousarray(self.p0.T)

    @cached_property
    def v0T(self) -> np.ndarray:
        """Release velocities as a contiguous (3, L) array."""
        return np.ascontiguousarray(self.v0.T)

    @cached_property
    def vh2(self) -> np.ndarray:
        """Squared horizontal release speed of each candidate (its v_pro is constant)."""
        return self.v0[:, 0] ** 2 + self.v0[:, 1] ** 2

    @staticmethod
    def build(candidates: Sequence[ReleaseCandidate], t_p: float, cfg: ThreatConfig,
              spatial: bool = True) -> ThreatSet:
        """Keep the candidates surviving at ``t_p`` (eq. 7); ``spatial=False`` sets R ≡ 0."""
        candidates = _in_window(candidates, t_p)  # cheap: landed ones go first
        try:  # every candidate well-formed: one array pass
            p0, v0, sc = _candidate_arrays(candidates, lambda x: x)
        except (TypeError, ValueError):  # some malformed: the per-candidate test
            p0, v0, sc = _candidate_arrays(surviving(candidates, t_p),
                                           lambda x: np.asarray(x, float).reshape(3))
        tl, Ts = sc[:, 0], sc[:, 1]
        keep = _finite_rows(p0, v0, sc) & (tl < t_p) & (t_p < tl + Ts)  # eq. 7
        return ThreatSet(
            t_p=float(t_p),
            dt=t_p - tl[keep],
            p0=p0[keep], v0=v0[keep],
            Ts=Ts[keep],
            alpha=cfg.alpha if spatial else 0.0,
            beta=cfg.beta if spatial else 0.0,
            gamma=cfg.gamma if spatial else 0.0,
            R_s=cfg.safety_radius_m, gravity=cfg.gravity)

    def radius(self, theta: np.ndarray) -> np.ndarray:
        """R(θ) with this set's coefficients (eq. 3)."""
        return radius(theta, self.alpha, self.beta, self.gamma)

    def radius_rate(self, theta: np.ndarray) -> np.ndarray:
        """dR/dθ."""
        return radius_rate(theta, self.alpha, self.beta)

    def state(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted position and velocity at θ (..., L) after release (eq. 2), each (3, ..., L)."""
        theta = np.asarray(theta, dtype=float)
        p = predict(self.p0, self.v0, theta, self.gravity)  # (..., L, 3)
        v = predict_velocity(self.v0, theta, self.gravity)
        return (np.ascontiguousarray(np.moveaxis(p, -1, 0)),
                np.ascontiguousarray(np.moveaxis(v, -1, 0)))


@dataclass(frozen=True)
class Risk:
    """Outcome of the risk test: ``margin_m`` = min over threats and times of
    ‖p_uav − p_pro‖ − (R + R_s) (negative = inside a grown envelope)."""

    at_risk: bool
    margin_m: float
    threat: int | None  # index into the surviving list of the worst threat
    t_abs: float | None  # trial time of the worst sample


def assess_risk(t_p: float, candidates: Sequence[ReleaseCandidate], cfg: ThreatConfig,
                position: np.ndarray | None = None,
                plan: Callable[[np.ndarray], np.ndarray] | None = None,
                spatial: bool = True) -> Risk:
    """Does the UAV position, or the planned trajectory, meet a grown envelope? (§III-B-1)

    ``position`` is tested as if the UAV stayed there for the remaining flight of every
    surviving candidate; ``plan`` (a function of trial time returning (n, 3) positions,
    e.g. ``Trajectory.evaluate``) is tested at matched times. Both are sampled every
    ``cfg.risk_check_dt_s`` from ``t_p`` to the last landing, plus the end points.
    """
    ts = ThreatSet.build(candidates, t_p, cfg, spatial=spatial)
    return risk_of(ts, cfg.risk_check_dt_s, position=position, plan=plan)


@njit(cache=True, error_model="numpy", nogil=True)
def _min_margin(pu: np.ndarray, rel: np.ndarray, p0: np.ndarray, v0: np.ndarray,
                dt: np.ndarray, Ts: np.ndarray, coef: np.ndarray
                ) -> tuple[float, int, int]:  # pragma: no cover - compiled
    # min over (time i, threat l) of ‖p_uav(t_p + rel_i) − p_pro(rel_i + Δt_l)‖ − R − R_s,
    # threats already landed skipped; the first minimum in (i, l) order. p_pro is eq. 2
    # (threat.ballistic.predict) and R eq. 3 (radius), inlined
    alpha, beta, gamma, R_s, g = coef[0], coef[1], coef[2], coef[3], coef[4]
    best = np.inf
    bi = -1
    bl = -1
    for i in range(rel.shape[0]):
        for l in range(dt.shape[0]):
            th = rel[i] + dt[l]
            if th > Ts[l]:
                continue
            d0 = pu[i, 0] - (p0[l, 0] + v0[l, 0] * th)
            d1 = pu[i, 1] - (p0[l, 1] + v0[l, 1] * th)
            d2 = pu[i, 2] - (p0[l, 2] + v0[l, 2] * th - (0.5 * g) * (th * th))
            m = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - ((alpha * th + beta) * th + gamma + R_s)
            if m < best:
                best = m
                bi = i
                bl = l
    return best, bi, bl


def risk_of(ts: ThreatSet, dt: float, position: np.ndarray | None = None,
            plan: Callable[[np.ndarray], np.ndarray] | None = None) -> Risk:
    """The risk test of :func:`assess_risk` on an already built :class:`ThreatSet`.

    The (time, threat) grid is one compiled loop over the distances of eq. 2's
    positions (no BLAS: the same bits on every CPU).
    """
    t_p = ts.t_p
    if ts.L == 0 or (position is None and plan is None):
        return Risk(False, float("inf"), None, None)
    horizon = float(np.max(ts.Ts - ts.dt))
    n = max(2, int(np.ceil(horizon / dt)) + 1)
    rel = np.linspace(0.0, horizon, n)  # time after t_p
    tracks = []
    if position is not None:
        pos = np.asarray(position, float).reshape(3)
        if np.all(np.isfinite(pos)):
            tracks.append(np.ascontiguousarray(np.broadcast_to(pos, (n, 3))))
    if plan is not None:
        tracks.append(np.ascontiguousarray(np.asarray(plan(t_p + rel), float).reshape(n, 3)))
    if not tracks:
        return Risk(False, float("inf"), None, None)
    coef = np.array([ts.alpha, ts.beta, ts.gamma, ts.R_s, ts.gravity], dtype=float)
    p0 = np.ascontiguousarray(ts.p0, dtype=float)
    v0 = np.ascontiguousarray(ts.v0, dtype=float)
    dts = np.ascontiguousarray(ts.dt, dtype=float)
    Ts = np.ascontiguousarray(ts.Ts, dtype=float)
    best: tuple[float, int | None, float | None] = (float("inf"), None, None)
    for pu in tracks:
        m, i, l = _min_margin(pu, rel, p0, v0, dts, Ts, coef)
        if m < best[0]:
            best = (float(m), int(l), float(t_p + rel[i]))
    return Risk(best[0] < 0.0, best[0], best[1], best[2])
