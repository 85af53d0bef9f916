"""``lu2022``: the avoidance planner of the Lu et al. 2022 baseline.

Reimplemented from the published description; detector replaced by a
colour-and-shape detector (see :mod:`dodgelab.perception.ball`). The public code
holds perception only; the avoidance follows the authors' follow-up (FAPP, arXiv
2312.08743) as ``shared/reference/baseline-and-peers.md`` summarises it: MINCO
trajectory optimisation with a cubic penalty on the clearance to the tracked ball's
predicted trajectory, the clearance inflated by the filter's position uncertainty,
and a repulsion fallback target when no plan is feasible.

Cost over x = [q (M-1)x3, tau (M)] (same variables, smoothness, time, feasibility
and duration-cover terms and weights as UAD, ``[planning]``):

    w_s J_s + w_t sum T + w_f chi_f (J_f + J_c) + J_b,
    J_b = int sum_threats w_c max(0, C(t) - ||p(t) - p_b(t)||)^3 dt,
    C(t) = clearance + plan_margin + k sigma(t)

with ``p_b(t), sigma(t)`` the threat's predicted positions and position std
linearly interpolated at the matched absolute time (zero outside its prediction
window). The risk test and the success check use ``C = clearance + k sigma``; the
plan is optimised against ``C + plan_margin`` because a cubic penalty's optimum
always sits a little inside its band. When the optimisation fails, or its plan
still violates ``C``, the repulsion fallback is taken if it does better: fly to the
point ``C + fallback_extra`` from the closest predicted ball point, perpendicular to
the ball's velocity, hold there until the ball has passed, then return to the goal.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dodgelab.config import BaselineConfig, Config, PlanningConfig
from dodgelab.detlinalg import dot, norm3
from dodgelab.perception.ball import LABEL, BallThreat
from dodgelab.planning import costs
from dodgelab.planning.lbfgs import NOT_FINITE, LbfgsParams, minimize
from dodgelab.planning.minco import Minco
from dodgelab.planning.objective import MincoObjective
from dodgelab.planning.protocol import CountingPlanner
from dodgelab.planning.trajectory import Trajectory
from dodgelab.planning.uad import PlanResult
from dodgelab.types import UavState

FALLBACK = "fallback"
_T_MIN = 0.02  # s: shortest piece of an initial guess


# ------------------------------------------------------------------- threat sampling


@dataclass(frozen=True)
class ThreatTrack:
    """One active threat as arrays: ``t`` (N,) absolute times, ``p`` (N, 3), ``sigma`` (N,)."""

    t: np.ndarray
    p: np.ndarray
    sigma: np.ndarray

    @staticmethod
    def of(th: BallThreat) -> ThreatTrack:
        return ThreatTrack(np.asarray(th.t_s, float), np.asarray(th.p, float),
                           np.asarray(th.sigma_m, float))

    def at(self, ta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray]:
        """Linear interpolation at absolute times ``ta`` (S,): (p_b (S, 3), dp_b/dt (S, 3),
        sigma (S,), dsigma/dt (S,), live (S,) bool = inside [t_0, t_N-1])."""
        t, p, s = self.t, self.p, self.sigma
        if len(t) == 1:
            z = np.zeros((len(ta), 3))
            return (np.broadcast_to(p[0], (len(ta), 3)).copy(), z, np.full(len(ta), s[0]),
                    np.zeros(len(ta)), np.abs(ta - t[0]) < 1e-9)
        k = np.clip(np.searchsorted(t, ta, side="right") - 1, 0, len(t) - 2)
        dt = np.maximum(t[k + 1] - t[k], 1e-12)
        al = (ta - t[k]) / dt
        dp = (p[k + 1] - p[k]) / dt[:, None]
        ds = (s[k + 1] - s[k]) / dt
        live = (ta >= t[0] - 1e-9) & (ta <= t[-1] + 1e-9)
        return p[k] + (al * dt)[:, None] * dp, dp, s[k] + al * dt * ds, ds, live


def active_threats(t: float, threats: Sequence[BallThreat], hold_s: float) -> list[BallThreat]:
    """The latest threat of each track created at or before ``t``, no older than
    ``hold_s`` and whose prediction window has not ended; finite ones only."""
    latest: dict[int, BallThreat] = {}
    for th in threats:
        if th.created_s > t + 1e-9 or t - th.created_s > hold_s or len(th.t_s) == 0:
            continue
        if float(th.t_s[-1]) < t:
            continue
        if not (np.all(np.isfinite(th.p)) and np.all(np.isfinite(th.t_s))
                and np.all(np.isfinite(th.sigma_m))):
            continue
        cur = latest.get(th.track_id)
        if cur is None or th.created_s > cur.created_s:
            latest[th.track_id] = th
    return [latest[k] for k in sorted(latest)]


def clearance_margin(t: float, tracks: Sequence[ThreatTrack], positions: Callable[
        [np.ndarray], np.ndarray], cfg: BaselineConfig, extra: float = 0.0
                     ) -> tuple[float, float | None, int | None]:
    """min over threats and sampled times >= t of ||p_uav - p_b|| - (C + extra), with
    the trial time and threat index of the worst sample (inf, None, None if no threat)."""
    best: tuple[float, float | None, int | None] = (float("inf"), None, None)
    for i, tk in enumerate(tracks):
        t1 = float(tk.t[-1])
        if t1 < t:
            continue
        n = max(2, int(np.ceil((t1 - t) / cfg.risk_dt_s)) + 1)
        ts = np.linspace(t, t1, n)
        pb, _, sg, _, live = tk.at(ts)
        pu = np.asarray(positions(ts), float).reshape(n, 3)
        m = np.linalg.norm(pu - pb, axis=1) - (cfg.clearance_m + cfg.k_sigma * sg + extra)
        m[~live] = np.inf
        j = int(np.argmin(m))
        if m[j] < best[0]:
            best = (float(m[j]), float(ts[j]), i)
    return best


# -------------------------------------------------------------------------- objective


def clearance_integrand(smp: costs.Samples, t0: float, tracks: Sequence[ThreatTrack],
                        C0: float, k: float, w: float) -> costs.Integrand:
    """P = w sum_threats h^3, h = max(0, C0 + k sigma(t) - ||p - p_b(t)||), t = t0 + tau,
    with dP/dp = -3 w h^2 d/||d|| and dP/dt = 3 w h^2 (k sigma' + d . p_b' / ||d||)."""
    M, K1 = smp.W.shape
    ta = t0 + smp.tau.reshape(-1)
    pu = smp.x[0].reshape(-1, 3)
    P = np.zeros(M * K1)
    gp = np.zeros((M * K1, 3))
    dPdt = np.zeros(M * K1)
    for tk in tracks:
        pb, dpb, sg, dsg, live = tk.at(ta)
        d = pu - pb
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        h = np.where(live, np.maximum(C0 + k * sg - n, 0.0), 0.0)
        if not h.any():
            continue
        h2 = h * h
        P += w * h2 * h
        gp -= (3.0 * w * h2 / n)[:, None] * d
        dPdt += 3.0 * w * h2 * (k * dsg + np.einsum("sk,sk->s", d, dpb) / n)
    return costs.Integrand(P.reshape(M, K1), [gp.reshape(M, K1, 3), None, None],
                           dPdt.reshape(M, K1))


class Lu2022Objective(MincoObjective):
    """The cost of the module docstring over x = [q (M-1)x3 row-major, tau (M)]."""

    def __init__(self, head: np.ndarray, tail: np.ndarray, M: int, t0: float,
                 tracks: Sequence[ThreatTrack], baseline: BaselineConfig,
                 planning: PlanningConfig, T_cover: float, T_max: float) -> None:
        self.minco = Minco(head, tail)
        self.M = M
        self.t0 = float(t0)
        self.tracks = list(tracks)
        self.bl = baseline
        self.cfg = planning
        self.T_cover = T_cover
        self.T_max = T_max
        self.n_evals = 0


    def integrand(self, smp: costs.Samples, itg: costs.Integrand) -> costs.Integrand:
        b = self.bl
        if self.tracks:  # J_b: cubic clearance penalty
            itg = itg + clearance_integrand(smp, self.t0, self.tracks,
                                            b.clearance_m + b.plan_margin_m, b.k_sigma, b.w_c)
        return itg


# ---------------------------------------------------------------------------- planner


class Lu2022Planner(CountingPlanner):
    """``lu2022`` — FAPP-style avoidance of the tracked ball (see module doc).

    ``plan(t, uav_state, threats, goal)``: keep the latest threat per track
    (:func:`active_threats`); when the current plan (or, without one, the UAV position)
    comes within the inflated clearance (:meth:`risk`), re-optimise warm-started from
    the current plan (cold: the repulsion escape); ``None`` keeps the current plan.
    """

    name = "lu2022"
    threat_kind = "ball_tracks"
    label = LABEL

    def __init__(self, baseline: BaselineConfig | None = None,
                 planning: PlanningConfig | None = None) -> None:
        self.bl = baseline or BaselineConfig()
        self.planning = planning or PlanningConfig()
        CountingPlanner.__init__(self)
        self.last: PlanResult | None = None

    @classmethod
    def from_config(cls, config: Config | None = None) -> Lu2022Planner:
        """Build from a whole :class:`~dodgelab.config.Config` (defaults if None)."""
        config = config or Config()
        return cls(config.baseline, config.planning)

    # --- risk ------------------------------------------------------------------------
    def risk(self, t: float, position: np.ndarray | None,
             plan_fn: Callable[[np.ndarray], np.ndarray] | None,
             threats: Sequence[BallThreat]) -> bool:
        """Does the UAV ``position`` (held) or the plan ``plan_fn`` (trial times -> (n, 3))
        come within ``clearance + k sigma`` of an active threat at matched times?"""
        return self.risk_margin(t, position, plan_fn, threats) < 0.0

    def risk_margin(self, t: float, position: np.ndarray | None,
                    plan_fn: Callable[[np.ndarray], np.ndarray] | None,
                    threats: Sequence[BallThreat]) -> float:
        """The smallest ``distance - (clearance + k sigma)`` of :meth:`risk` (inf: none)."""
        tracks = [ThreatTrack.of(th) for th in active_threats(t, threats, self.bl.threat_hold_s)]
        out = float("inf")
        if not tracks:
            return out
        if position is not None:
            pos = np.asarray(position, float).reshape(3)
            if np.all(np.isfinite(pos)):
                out = min(out, clearance_margin(t, tracks, lambda ts: np.broadcast_to(
                    pos, (len(ts), 3)), self.bl)[0])
        if plan_fn is not None:
            out = min(out, clearance_margin(t, tracks, plan_fn, self.bl)[0])
        return out

    # --- the planner interface --------------------------------------------------------
    def plan(self, t: float, uav_state: UavState, threats: list[BallThreat],
             goal: np.ndarray) -> Trajectory | None:
        """Replan when at risk; ``None`` keeps the current plan (see class docstring)."""
        state = self.finite_state(t, uav_state, goal)
        if state is None:
            return None
        p, v, a, goal = state
        act = active_threats(t, threats, self.bl.threat_hold_s)
        if not act:
            return None
        cur = self.current if self.current is not None and self.current.t_end > t else None
        if not self.risk(t, None if cur else p, cur.evaluate if cur else None, act):
            return None
        w0 = time.perf_counter()
        res = self.solve(t, UavState(t, p, v, a), act, goal, warm=cur)
        self._count.add(res.n_evals, (time.perf_counter() - w0) * 1e3)
        self.last = res
        if res.trajectory is None:
            return None
        self.current = res.trajectory
        return res.trajectory

    def solve(self, t: float, uav_state: UavState, threats: Sequence[BallThreat],
              goal: np.ndarray, warm: Trajectory | None = None) -> PlanResult:
        """Optimise from ``uav_state`` at ``t`` to rest at ``goal`` against ``threats``
        (already the active ones); fall back to the repulsion escape when that fails."""
        c, b = self.planning, self.bl
        M = max(3, int(c.pieces))
        tracks = [ThreatTrack.of(th) for th in threats]
        head = np.stack([uav_state.p, uav_state.v, uav_state.a]).astype(float)
        goal = np.asarray(goal, float).reshape(3)
        tail = np.stack([goal, np.zeros(3), np.zeros(3)])
        T_cover = self._cover(t, head[0], goal, tracks)
        T_max = max(b.horizon_s, 2.0 * norm3(goal - head[0]) / c.v_max,
                    T_cover)
        obj = Lu2022Objective(head, tail, M, t, tracks, b, c, T_cover, T_max)
        target = self.repulsion_target(t, head[0], tracks)
        guesses = [self._escape_guess(head[0], target, goal, M, T_cover, T_max)]
        if warm is not None and warm.t_end - t > 0.1:
            guesses.append(self._warm_guess(t, warm, M, T_cover))
        best_x, best_f = None, float("inf")
        for q, T in guesses:
            x = obj.join(q, T)
            f, _ = obj(x)
            if f < best_f:
                best_x, best_f = x, f
        fb = self._fallback(t, head, target, goal, T_cover)
        fb_margin = self._margin(t, fb, tracks)
        if best_x is None:
            return PlanResult(fb, float("inf"), obj.n_evals, 0, FALLBACK)
        params = LbfgsParams(mem_size=c.lbfgs_memory, past=c.lbfgs_past, delta=c.lbfgs_delta,
                             max_iterations=b.max_iterations)
        res = minimize(obj, best_x, params)
        x = res.x if np.isfinite(res.f) else best_x
        q, T = obj.split(x)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(T))):
            return PlanResult(fb, float("inf"), obj.n_evals, res.n_iter, FALLBACK)
        obj.minco.set(q, T)
        traj = Trajectory(float(t), T.copy(), obj.minco.coeffs.copy())
        margin = self._margin(t, traj, tracks)
        if res.status == NOT_FINITE or (margin < 0.0 and fb_margin > margin):
            return PlanResult(fb, float(min(res.f, best_f)), obj.n_evals, res.n_iter, FALLBACK)
        return PlanResult(traj, float(min(res.f, best_f)), obj.n_evals, res.n_iter, res.status,
                          res.memory)

    # --- helpers ----------------------------------------------------------------------
    def _margin(self, t: float, traj: Trajectory, tracks: Sequence[ThreatTrack]) -> float:
        return clearance_margin(t, tracks, traj.evaluate, self.bl)[0]

    def _cover(self, t: float, p: np.ndarray, goal: np.ndarray,
               tracks: Sequence[ThreatTrack]) -> float:
        """How long the plan must last: until every threat has passed its closest point
        to the UAV and to the goal (+0.3 s), capped at the horizon."""
        t_pass = t
        for tk in tracks:
            ts = np.linspace(max(t, float(tk.t[0])), float(tk.t[-1]), 61)
            pb = tk.at(ts)[0]
            for ref in (p, goal):
                t_pass = max(t_pass, float(ts[int(np.argmin(np.linalg.norm(pb - ref, axis=1)))]))
        return float(min(self.bl.horizon_s, max(t_pass - t + 0.3, 0.3)))

    def repulsion_target(self, t: float, p: np.ndarray,
                         tracks: Sequence[ThreatTrack]) -> np.ndarray:
        """Away from the predicted closest point, perpendicular to the ball's velocity,
        to ``C + fallback_extra`` from the ball's line; never below ``min_height_m``."""
        b = self.bl
        pos = np.asarray(p, float).reshape(3)
        m, tw, i = clearance_margin(t, tracks, lambda ts: np.broadcast_to(pos, (len(ts), 3)), b)
        if tw is None or i is None:
            return pos.copy()
        pc, vb, sg, _, _ = tracks[i].at(np.array([tw]))
        pc, vb = pc[0], vb[0]
        C = b.clearance_m + b.k_sigma * float(sg[0]) + b.fallback_extra_m
        vn = norm3(vb)
        vhat = vb / vn if vn > 1e-9 else np.array([1.0, 0.0, 0.0])
        r = pos - pc
        rp = r - dot(r, vhat) * vhat  # from the ball's line, perpendicular to its velocity
        perp = norm3(rp)
        side = np.cross(vhat, np.array([0.0, 0.0, 1.0]))
        if norm3(side) < 1e-6:
            side = np.array([1.0, 0.0, 0.0])
        side /= norm3(side)
        if perp < 1e-3:
            rp = side.copy()
        dirn = rp / norm3(rp)
        dist = max(C - perp, 0.0)
        target = pos + dirn * dist
        if target[2] < self.planning.min_height_m:  # do not dodge into the floor: sideways
            s = side if dot(side, rp) >= 0 else -side
            target = pos + s * max(C - abs(dot(r, s)), 0.0)
            target[2] = max(target[2], self.planning.min_height_m)
        return target

    def _escape_guess(self, p0: np.ndarray, e: np.ndarray, goal: np.ndarray, M: int,
                      T_cover: float, T_max: float) -> tuple[np.ndarray, np.ndarray]:
        """Out to the repulsion target, hold until the ball has passed, back to the goal."""
        Tu = max(T_max, T_cover)
        t_out = self._t_move(norm3(e - p0))
        t_out = min(max(t_out, 0.2), 0.5 * Tu)
        hold = min(max(T_cover, t_out + 0.2), 0.8 * Tu)
        nb = M - 2
        w = (np.arange(1, nb) / nb)[:, None]
        q = np.vstack([e, e, e + w * (goal - e)])
        T = np.concatenate([[t_out, hold - t_out], np.full(nb, (Tu - hold) / nb)])
        return q, np.maximum(T, _T_MIN)

    def _warm_guess(self, t: float, warm: Trajectory, M: int,
                    T_cover: float) -> tuple[np.ndarray, np.ndarray]:
        """The rest of the current plan, resampled at M equal pieces."""
        Tu = max(warm.t_end - t, T_cover, M * _T_MIN)
        ts = t + np.arange(1, M) * (Tu / M)
        return warm.evaluate(ts), np.full(M, Tu / M)

    def _t_move(self, D: float) -> float:
        """Rest-to-rest time for distance D at the planner's limits (bang-bang, x1.3)."""
        c = self.planning
        t_acc = 2.0 * np.sqrt(max(D, 0.0) / c.a_max)
        return 1.3 * max(t_acc, D / c.v_max)

    def _fallback(self, t: float, head: np.ndarray, target: np.ndarray, goal: np.ndarray,
                  T_cover: float) -> Trajectory:
        """The repulsion escape as a 3-piece MINCO (no optimisation)."""
        t_out = max(self._t_move(norm3(target - head[0])), 0.2)
        hold = max(T_cover - t_out, 0.05)
        t_back = max(self._t_move(norm3(goal - target)), 0.5)
        m = Minco(head, np.stack([goal, np.zeros(3), np.zeros(3)]))
        T = np.array([t_out, hold, t_back])
        m.set(np.stack([target, target]), T)
        return Trajectory(float(t), T, m.coeffs.copy())
