"""UAD: uncertainty-aware dodging by MINCO spatial–temporal optimisation (§III-B-2, eq. 6).

The planner minimises, over interior waypoints q and unconstrained times τ (T = T(τ),
GCOPTER's map), the cost of eq. 6

    ω_s J_s + ω_o χ_o J_o + ω_t J_t + ω_f χ_f (J_f + J_c) + ω_d χ_d J_d + ω_v χ_v J_v

with the paper's ω and penalty scales χ (``PlanningConfig``; GCOPTER keeps the same
kind of constant inside its penalties — with the paper's ω alone, the jerk energy of
a dodge outweighs eq. 8 by orders of magnitude). The trajectory starts at the UAV
state at the planning time t_p and ends at rest at the goal.

Choices the paper leaves open (each a ``PlanningConfig`` parameter, provenance
``assumed``):

- J_c bounds the total duration: at least until the last surviving candidate lands
  (capped at the horizon T = 4 s), since the end state is held afterwards and a plan
  that ends early could park the UAV in the projectile's path; at most
  max(T, 2‖goal − p‖/v_max).
- J_d plans against R(θ) + R_s + ``clearance_margin_m`` (eq. 8 is a soft penalty: its
  optimum overlaps the envelope a little) plus ``sample_gap_factor``·(‖v_pro‖ +
  v_max)·T_i/K, so the plan cannot slip a fast ball between two cost samples.
- J_d and J_v sum over the candidates still in flight at each sample (θ ≤ T_s);
  J_v fades out over the last 0.1 s of flight so the cost stays continuous.
- The solve is capped (cold ``lbfgs_max_iterations``, warm
  ``lbfgs_warm_max_iterations``); only when the result still fails the risk test does
  it continue (``lbfgs_extra_iterations``). A warm start that still fails, with a risk
  margin ``retry_margin_drop_m`` worse than the plan it refines (a new threat), is
  compared with a cold start (``lbfgs_retry_max_iterations``) and the safer plan kept.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dodgelab.config import Config, PlanningConfig, ThreatConfig
from dodgelab.detlinalg import norm3
from dodgelab.errors import ConfigError
from dodgelab.planning import costs, kernels
from dodgelab.planning.lbfgs import NOT_FINITE, LbfgsMemory, LbfgsParams, LbfgsResult
from dodgelab.planning.minco import Minco, eval_pieces
from dodgelab.planning.objective import MincoObjective
from dodgelab.planning.protocol import CountingPlanner
from dodgelab.planning.trajectory import Trajectory
from dodgelab.threat.ivory import Risk, ThreatSet, is_finite_candidate, risk_of
from dodgelab.types import ReleaseCandidate, UavState

_T_MIN = 0.02  # s: shortest piece of an initial guess
# the escape guesses' grid: 24 times over each candidate's flight, eight directions
# across the most dangerous one's path, twelve distances (as numpy computes them)
_ESC_S = np.linspace(0.0, 1.0, 24)
_ESC_ANG = np.arange(8) * (np.pi / 4)
# cos/sin of those angles written out (numpy's cos/sin dispatch on the CPU's SIMD level;
# these are the values at the float angles, checked against math.cos/sin in the tests)
_ESC_COS = np.array([float.fromhex(h) for h in (
    "0x1.0000000000000p+0", "0x1.6a09e667f3bcdp-1", "0x1.1a62633145c07p-54",
    "-0x1.6a09e667f3bccp-1", "-0x1.0000000000000p+0", "-0x1.6a09e667f3bcep-1",
    "-0x1.a79394c9e8a0ap-53", "0x1.6a09e667f3bcbp-1")])
_ESC_SIN = np.array([float.fromhex(h) for h in (
    "0x0.0p+0", "0x1.6a09e667f3bccp-1", "0x1.0000000000000p+0", "0x1.6a09e667f3bcdp-1",
    "0x1.1a62633145c07p-53", "-0x1.6a09e667f3bccp-1", "-0x1.0000000000000p+0",
    "-0x1.6a09e667f3bcep-1")])
_ESC_D = np.linspace(0.25, 3.0, 12)


def obstacles_from_config(items: Sequence[dict]) -> list[costs.Obstacle]:
    """``[{type="sphere", center=[x,y,z], radius=r} | {type="box", lo=[..], hi=[..]}]``
    (``planning.obstacles``); a malformed entry raises :class:`ConfigError`."""
    out: list[costs.Obstacle] = []
    for i, it in enumerate(items):
        try:
            kind = str(it.get("type", "")).lower()
            if kind == "sphere":
                ob: costs.Obstacle = costs.Sphere(np.asarray(it["center"], float).reshape(3),
                                                  float(it["radius"]))
            elif kind == "box":
                ob = costs.Box(np.asarray(it["lo"], float).reshape(3),
                               np.asarray(it["hi"], float).reshape(3))
            else:
                raise ValueError(f"type must be 'sphere' or 'box', not {kind!r}")
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"config planning.obstacles[{i}]: {exc}; expected {{type=\"sphere\", "
                "center=[x, y, z], radius=r} or {type=\"box\", lo=[..], hi=[..]}") from None
        out.append(ob)
    return out


@dataclass
class PlanResult:
    """One solve: the trajectory (None if nothing finite was found), its cost, the
    number of cost evaluations and iterations, and the optimiser's status."""

    trajectory: Trajectory | None
    cost: float
    n_evals: int
    n_iter: int
    status: str
    memory: LbfgsMemory | None = None
    margin_m: float = float("nan")  # risk margin of the trajectory (§III-B-1), if tested




def obstacle_array(obstacles: Sequence[costs.Obstacle]) -> np.ndarray:
    """The obstacles as rows for the compiled objective: [0, centre, radius, 0, 0] for a
    sphere, [1, lo, hi] for a box (``kernels.uad_eval``)."""
    out = np.zeros((len(obstacles), 7))
    for i, ob in enumerate(obstacles):
        if isinstance(ob, costs.Sphere):
            out[i, 1:4] = np.asarray(ob.center, float).reshape(3)
            out[i, 4] = float(ob.radius)
        else:
            out[i, 0] = 1.0
            out[i, 1:4] = np.asarray(ob.lo, float).reshape(3)
            out[i, 4:7] = np.asarray(ob.hi, float).reshape(3)
    return out


_NO_START = np.zeros(0)  # uad_lbfgs: no known evaluation at the start point


def _memory_rows(memory: LbfgsMemory | None, m: int, shape: tuple[int, ...]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The newest ≤ m pairs of ``memory`` of this ``shape`` as two (r, n) arrays (as
    :func:`~dodgelab.planning.lbfgs.minimize` seeds them)."""
    n = shape[0]
    if memory is None:
        return np.zeros((0, n)), np.zeros((0, n))
    S, Y = memory.S[-m:], memory.Y[-m:]
    if len(S) != len(Y):
        raise ValueError("LbfgsMemory: S and Y differ in length")
    if not all(si.shape == shape for si in S):
        keep = [i for i, si in enumerate(S) if si.shape == shape]
        S, Y = [S[i] for i in keep], [Y[i] for i in keep]
    return (np.array(S, dtype=float).reshape(len(S), n),
            np.array(Y, dtype=float).reshape(len(Y), n))


class UadObjective(MincoObjective):
    """Cost of eq. 6 over x = [q (M-1)×3 row-major, τ (M)], with its gradient.

    ``__call__`` runs the compiled kernel (:func:`dodgelab.planning.kernels.uad_eval`);
    :meth:`reference` is the numpy code it must equal (the tests compare them)."""

    def __init__(self, head: np.ndarray, tail: np.ndarray, M: int, threats: ThreatSet,
                 planning: PlanningConfig, obstacles: Sequence[costs.Obstacle],
                 T_cover: float, T_max: float) -> None:
        self.minco = Minco(head, tail)
        self.M = M
        self.threats = threats
        self.cfg = planning
        self.obstacles = list(obstacles)
        self.T_cover = T_cover
        self.T_max = T_max
        self.n_evals = 0
        c = planning
        L = threats.L
        thr = np.empty((8, L))
        thr[0] = threats.dt
        thr[1:4] = np.asarray(threats.p0, float).reshape(L, 3).T
        thr[4:7] = np.asarray(threats.v0, float).reshape(L, 3).T
        thr[7] = threats.Ts
        params = dict(w_s=c.w_s, w_t=c.w_t, w_f_chi_f=c.w_f * c.chi_f,
                      w_o_chi_o=c.w_o * c.chi_o, w_d_chi_d=c.w_d * c.chi_d,
                      w_v_chi_v=c.w_v * c.chi_v, epsilon=c.epsilon, gap=c.sample_gap_factor,
                      v_max=c.v_max, a_max=c.a_max, mu=c.smoothing_mu, taper=costs.V_TAPER_S,
                      clearance=c.obstacle_clearance_m, T_cover=T_cover, T_max=T_max,
                      K=c.samples_per_piece, alpha=threats.alpha, beta=threats.beta,
                      gamma=threats.gamma, R_s=threats.R_s, gravity=threats.gravity)
        self._args = (np.stack([self.minco.head, self.minco.tail]), thr,
                      obstacle_array(self.obstacles),
                      np.array([params[k] for k in kernels.PARAMS], dtype=float))

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        self.n_evals += 1
        if x.shape != (4 * self.M - 3,):
            raise ValueError(f"x has shape {x.shape}, expected ({4 * self.M - 3},)")
        J, g = kernels.uad_eval(np.ascontiguousarray(x, dtype=float), *self._args)
        return float(J), g

    def minimize(self, x0: np.ndarray, params: LbfgsParams,
                 memory: LbfgsMemory | None = None,
                 start: tuple[float, np.ndarray] | None = None) -> LbfgsResult:
        """:func:`~dodgelab.planning.lbfgs.minimize` of this objective as one compiled call
        (:func:`dodgelab.planning.kernels.uad_lbfgs`): the same iterates, evaluations,
        status and memory (the tests compare the two); the evaluations count in
        ``n_evals``. ``start``: this objective's (cost, gradient) at ``x0`` when the
        caller has them (the optimiser then does not repeat that evaluation; it still
        counts it, as the reference does, so the count and what the latency model
        charges for it do not change)."""
        x = np.array(x0, dtype=float)
        n = x.shape[0]
        if x.shape != (4 * self.M - 3,):
            raise ValueError(f"x has shape {x.shape}, expected ({4 * self.M - 3},)")
        m = max(1, params.mem_size)
        mS, mY = _memory_rows(memory, m, x.shape)
        lp = np.array([float(getattr(params, k)) for k in kernels.LBFGS_PARAMS])
        f0, g0 = (0.0, _NO_START) if start is None else (
            float(start[0]), np.ascontiguousarray(start[1], dtype=float).reshape(n))
        xo, f, g, it, ev, st, S, Y, k = kernels.uad_lbfgs(x, *self._args,
                                                           mS, mY, m, lp, f0, g0)
        self.n_evals += int(ev)
        # the rows of the kernel's fresh arrays (nothing else holds them)
        mem = None if k < 0 else LbfgsMemory(list(S[:k]), list(Y[:k]))
        return LbfgsResult(xo, float(f), g, int(it), int(ev), kernels.LBFGS_STATUS[st], mem)

    def reference(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The same cost and gradient by the numpy code of :class:`MincoObjective`."""
        return MincoObjective.__call__(self, x)

    def terms(self, x: np.ndarray) -> dict[str, float]:
        """Each weighted term of the cost at ``x`` (for reports and debugging)."""
        c = self.cfg
        q, T = self.split(x)
        self.minco.set(q, T)
        co, K = self.minco.coeffs, c.samples_per_piece
        out = {"J_s": c.w_s * costs.cost_s(co, T)[0], "J_t": c.w_t * float(np.sum(T)),
               "J_f": c.w_f * c.chi_f * costs.cost_f(co, T, K, c.v_max, c.a_max,
                                                     c.smoothing_mu)[0],
               "J_c": c.w_f * c.chi_f * costs.cost_cover(co, T, self.T_cover, self.T_max,
                                                         c.smoothing_mu)[0],
               "J_o": c.w_o * c.chi_o * costs.cost_o(co, T, K, self.obstacles,
                                                     c.obstacle_clearance_m,
                                                     c.smoothing_mu)[0] if self.obstacles
               else 0.0,
               "J_d": c.w_d * c.chi_d * costs.cost_d(co, T, K, self.threats,
                                                     c.sample_gap_factor, c.v_max)[0],
               "J_v": c.w_v * c.chi_v * costs.cost_v(co, T, K, self.threats, c.epsilon)[0]}
        return out

    def integrand(self, smp: costs.Samples, itg: costs.Integrand) -> costs.Integrand:
        c = self.cfg
        if self.obstacles:  # J_o
            itg = itg + costs.obstacle_integrand(smp, self.obstacles, c.obstacle_clearance_m,
                                                 c.smoothing_mu, c.w_o * c.chi_o)
        if self.threats.L:  # J_d (eq. 8) and J_v (eq. 10)
            itg = itg + costs.threat_integrand(smp, self.threats, c.w_d * c.chi_d,
                                               c.w_v * c.chi_v, c.epsilon,
                                               gap=c.sample_gap_factor, v_max=c.v_max)
        return itg


class UadPlanner(CountingPlanner):
    """``uad`` — the paper's planner: every surviving trajectory and the ivory radius.

    On each call it keeps the candidates surviving at ``t`` (eq. 7), tests the risk
    (the current plan, or the UAV position when there is none, against every envelope
    grown by R_s) and, only when at risk, re-optimises eq. 6 warm-started from the
    current plan and the optimiser memory that made it (cold: a straight escape across
    the most dangerous candidate's path, a hold, then back to the goal). Returns the
    new trajectory, or ``None`` to keep the current plan (no surviving threat, no risk,
    non-finite input, or no finite solution). Non-finite candidates are ignored. A
    start state beyond the limits is accepted as it is (the head state is fixed; J_f
    brings the rest of the plan back within them). Construct from config sections;
    call :meth:`reset` per trial. ``last`` holds the last :class:`PlanResult`.
    """

    name = "uad"
    threat_kind = "release_candidates"
    spatial = True  # R(t) from the ivory model (False: R ≡ 0)

    def __init__(self, planning: PlanningConfig | None = None,
                 threat: ThreatConfig | None = None,
                 obstacles: Sequence[costs.Obstacle] | None = None) -> None:
        self.planning = planning or PlanningConfig()
        self.threat = threat or ThreatConfig()
        self.obstacles = list(obstacles) if obstacles is not None else obstacles_from_config(
            self.planning.obstacles)
        CountingPlanner.__init__(self)
        self.last: PlanResult | None = None
        self._memory: LbfgsMemory | None = None  # L-BFGS pairs of the solve behind current
        self._margin: float | None = None  # its risk margin against the threats it faced

    @classmethod
    def from_config(cls, config: Config | None = None) -> UadPlanner:
        """Build from a whole :class:`~dodgelab.config.Config` (defaults if None)."""
        config = config or Config()
        return cls(config.planning, config.threat)

    def reset(self, plan: Trajectory | None = None) -> None:
        """Forget the current plan (new trial), or set it."""
        CountingPlanner.reset(self, plan)
        self._memory = None
        self._margin = None

    # --- which threats this variant believes in ------------------------------------
    def select(self, candidates: Sequence[ReleaseCandidate]) -> list[ReleaseCandidate]:
        """The candidates this variant plans against (all of them for ``uad``)."""
        return list(candidates)

    def threat_set(self, t: float, candidates: Sequence[ReleaseCandidate]) -> ThreatSet:
        """Surviving selected candidates at ``t`` with this variant's radius."""
        return ThreatSet.build(self.select(candidates), t, self.threat, spatial=self.spatial)

    # --- the planner interface -----------------------------------------------------
    def plan(self, t: float, uav_state: UavState, threats: list[ReleaseCandidate],
             goal: np.ndarray) -> Trajectory | None:
        """Replan when at risk; ``None`` keeps the current plan (see class docstring)."""
        state = self.finite_state(t, uav_state, goal)
        if state is None:
            return None
        p, v, a, goal = state
        # the threat set keeps only finite candidates surviving at t (eq. 7)
        ts = ThreatSet.build(self.select(threats), t, self.threat, spatial=self.spatial)
        if ts.L == 0:
            return None
        cur = self.current if self.current is not None and self.current.t_end > t else None
        # Without a plan of its own, the UAV's "planned trajectory" (§III-B-1) is its current
        # motion: test the position and the constant-velocity extrapolation of the state.
        def current_motion(ts: np.ndarray) -> np.ndarray:
            return p[None, :] + v[None, :] * (np.asarray(ts, float) - t)[:, None]

        risk = risk_of(ts, self.threat.risk_check_dt_s, position=None if cur else p,
                       plan=cur.evaluate if cur else current_motion)
        if not risk.at_risk:
            return None
        w0 = time.perf_counter()
        res = self.solve(t, UavState(t, p, v, a), ts, goal, warm=cur,
                         memory=self._memory if cur is not None else None,
                         prev_margin=self._margin if cur is not None else None)
        self._count.add(res.n_evals, (time.perf_counter() - w0) * 1e3)
        self.last = res
        if res.trajectory is None:
            return None
        self.current = res.trajectory
        self._memory = res.memory
        self._margin = res.margin_m if np.isfinite(res.margin_m) else None
        return res.trajectory

    def solve(self, t: float, uav_state: UavState, threats: ThreatSet, goal: np.ndarray,
              warm: Trajectory | None = None, memory: LbfgsMemory | None = None,
              max_iterations: int | None = None, prev_margin: float | None = None
              ) -> PlanResult:
        """Optimise eq. 6 from ``uav_state`` at ``t`` to rest at ``goal`` against
        ``threats`` (built at ``t``); warm-start from the plan ``warm`` (and the
        optimiser ``memory`` of the solve that made it) when given. ``max_iterations``
        overrides the configured cap. ``prev_margin`` is the risk margin ``warm`` had
        against the threats it was planned for: a warm result still at risk is
        compared with a cold start only when its margin is worse than that by
        ``retry_margin_drop_m`` (or ``prev_margin`` is None) — a new threat, not the
        same one a step later."""
        c = self.planning
        M = max(1, int(c.pieces))
        head = np.stack([uav_state.p, uav_state.v, uav_state.a]).astype(float)
        goal = np.asarray(goal, float).reshape(3)
        tail = np.stack([goal, np.zeros(3), np.zeros(3)])
        T_cover = float(min(c.horizon_s, np.max(threats.Ts - threats.dt))) if threats.L \
            else 0.0
        T_max = max(c.horizon_s, 2.0 * norm3(goal - head[0]) / c.v_max,
                    T_cover)
        inflated = dataclasses.replace(threats, R_s=threats.R_s + c.clearance_margin_m)
        obj = UadObjective(head, tail, M, inflated, c, self.obstacles, T_cover, T_max)
        return self._optimise(obj, t, threats, goal, warm, memory, max_iterations,
                              prev_margin)

    def _optimise(self, obj: UadObjective, t: float, threats: ThreatSet, goal: np.ndarray,
                  warm: Trajectory | None, memory: LbfgsMemory | None,
                  max_iterations: int | None, prev_margin: float | None) -> PlanResult:
        """The body of :meth:`solve` on its objective ``obj`` (which a cold retry reuses:
        the same problem); the evaluations counted are this call's."""
        c = self.planning
        M = obj.M
        head = obj.minco.head
        T_cover, T_max = obj.T_cover, obj.T_max
        n0 = obj.n_evals
        guesses = []
        is_warm = warm is not None and warm.t_end - t > 0.1
        if is_warm:
            guesses.append(self._warm_guess(t, warm, M, T_cover))
        else:
            memory = None
        if not guesses:
            guesses = self._escape_guesses(head[0], goal, threats, M, T_cover, T_max)
        best_x, best_f, best_g = None, float("inf"), None
        for q, T in guesses:
            x = obj.join(q, T)
            f, g = obj(x)
            if f < best_f:
                best_x, best_f, best_g = x, f, g
        if best_x is None:
            return PlanResult(None, float("inf"), obj.n_evals - n0, 0, NOT_FINITE)
        params = LbfgsParams(mem_size=c.lbfgs_memory, past=c.lbfgs_past, delta=c.lbfgs_delta,
                             max_iterations=max_iterations if max_iterations is not None
                             else c.lbfgs_warm_max_iterations if is_warm
                             else c.lbfgs_max_iterations, interpolate=c.lbfgs_interpolate)
        res = obj.minimize(best_x, params, memory, start=(best_f, best_g))
        if np.isfinite(res.f) and c.lbfgs_extra_iterations > 0 and self._at_risk(
                obj, res.x, threats):
            # the capped solve still fails the risk test: keep iterating
            more = obj.minimize(res.x, dataclasses.replace(
                params, max_iterations=c.lbfgs_extra_iterations), res.memory,
                start=(res.f, res.g))
            if more.f <= res.f:
                more.n_iter += res.n_iter
                res = more
        x = res.x if np.isfinite(res.f) else best_x
        q, T = obj.split(x)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(T))):
            return PlanResult(None, float("inf"), obj.n_evals - n0, res.n_iter, NOT_FINITE)
        obj.minco.set(q, T)
        traj = Trajectory(float(t), T.copy(), obj.minco.coeffs.copy())
        risk = self._risk(traj, threats)
        out = PlanResult(traj, float(min(res.f, best_f)), obj.n_evals - n0, res.n_iter,
                         res.status, res.memory, risk.margin_m)
        if (is_warm and risk.at_risk and c.lbfgs_retry_max_iterations > 0
                and (prev_margin is None or c.retry_every_failing_replan
                     or risk.margin_m < prev_margin - c.retry_margin_drop_m)):
            # the warm start sits in a basin that cuts an envelope: try a cold start and
            # keep the safer plan
            cold = self._optimise(obj, t, threats, goal, None, None,
                                  c.lbfgs_retry_max_iterations, None)
            n = out.n_evals + cold.n_evals
            if cold.trajectory is not None and cold.margin_m > risk.margin_m:
                out = cold
            out.n_evals = n
        return out

    def _risk(self, traj: Trajectory, threats: ThreatSet) -> Risk:
        """The risk test (§III-B-1) of ``traj`` against ``threats``."""
        return risk_of(threats, self.threat.risk_check_dt_s, plan=traj.evaluate)

    def _at_risk(self, obj: UadObjective, x: np.ndarray, threats: ThreatSet) -> bool:
        """Does the plan at ``x`` fail the risk test (§III-B-1) against ``threats``?"""
        q, T = obj.split(x)
        obj.minco.set(q, T)
        co = obj.minco.coeffs.copy()
        return risk_of(threats, self.threat.risk_check_dt_s,
                       plan=lambda t: eval_pieces(co, T, t - threats.t_p)).at_risk

    # --- initial guesses -----------------------------------------------------------
    def _warm_guess(self, t: float, warm: Trajectory, M: int,
                    T_cover: float) -> tuple[np.ndarray, np.ndarray]:
        """The rest of the previous plan from ``t``: its remaining pieces (the current one
        shortened), the longest split in half until there are M, merged beyond M."""
        ends = warm.t0 + np.cumsum(warm.T)
        keep = ends > t + 1e-6
        T = list(np.diff(np.concatenate(([t], ends[keep]))))
        q = list(warm.evaluate(ends[keep][:-1]))
        while len(T) < M:  # split the longest piece at its middle
            i = int(np.argmax(T))
            t_mid = t + float(np.sum(T[:i])) + 0.5 * T[i]
            T[i:i + 1] = [0.5 * T[i], 0.5 * T[i]]
            q.insert(i, warm.evaluate(t_mid))
        while len(T) > M:  # merge the shortest adjacent pair
            i = int(np.argmin(np.add(T[:-1], T[1:])))
            T[i:i + 2] = [T[i] + T[i + 1]]
            del q[i]
        Ta = np.maximum(np.array(T), _T_MIN)
        if Ta.sum() < T_cover:  # stretch to outlast the threats
            Ta *= T_cover / Ta.sum()
        return np.array(q).reshape(M - 1, 3), Ta

    def _escape_guesses(self, p0: np.ndarray, goal: np.ndarray, ts: ThreatSet, M: int,
                        T_cover: float, T_max: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Straight escapes: out to the nearest clear point in one of eight directions
        across the most dangerous candidate's path, hold until the threats have landed,
        then straight back to the goal. The best two (least escape distance) are kept."""
        c = self.planning
        if ts.L == 0:
            Tu = max(norm3(goal - p0) / (0.5 * c.v_max), M * _T_MIN, 0.5)
            s = np.arange(1, M) / M
            return [(p0 + s[:, None] * (goal - p0), np.full(M, Tu / M))]
        dt = np.ascontiguousarray(ts.dt, dtype=float)
        # θ over each flight, eq. 2's state there (3, n, L) and R(θ) + R_s: one compiled
        # pass, the bits of ts.state / ts.radius
        theta, pp, vp, rad = kernels.escape_grid(
            _ESC_S, np.ascontiguousarray(ts.p0, dtype=float),
            np.ascontiguousarray(ts.v0, dtype=float), dt,
            np.ascontiguousarray(ts.Ts, dtype=float),
            np.array([ts.alpha, ts.beta, ts.gamma, ts.R_s, ts.gravity]))
        order, first, pts, t_arr = kernels.escape_choice(
            np.ascontiguousarray(p0, dtype=float), pp, vp, rad, theta, dt, _ESC_COS,
            _ESC_SIN, _ESC_D, float(c.min_height_m), float(c.escape_margin))
        out = []
        Tu = max(T_max, T_cover)
        for k in order[:2]:
            e = pts[k, first[k]]
            if M == 1:
                out.append((np.zeros((0, 3)), np.array([Tu])))
                continue
            t_out = min(max(t_arr, 0.2), 0.5 * Tu)
            hold = min(max(T_cover, t_out + 0.2), 0.8 * Tu)
            if M == 2:
                q, T = e[None, :], np.array([hold, Tu - hold])
            else:
                nb = M - 2
                w = (np.arange(1, nb) / nb)[:, None]
                q = np.vstack([e, e, e + w * (goal - e)])
                T = np.concatenate([[t_out, hold - t_out], np.full(nb, (Tu - hold) / nb)])
            out.append((q, np.maximum(T, _T_MIN)))
        return out


class UadNoTemporalPlanner(UadPlanner):
    """``uad-notemporal`` (Ours-NoTemporal, §IV-C): "solely considers the single projectile
    trajectory predicted at the current timestep" — of the candidates of the latest
    perception step (``created_s`` = the latest), the one whose release instant is the
    latest, per person and joint; with the ivory radius. Everything else as ``uad``."""

    name = "uad-notemporal"

    def select(self, candidates: Sequence[ReleaseCandidate]) -> list[ReleaseCandidate]:
        """The current step's newest release hypothesis (one per person and joint)."""
        fin = [c for c in candidates if is_finite_candidate(c)]
        if not fin:
            return []
        latest = max(c.created_s for c in fin)
        newest: dict[tuple[int, int], ReleaseCandidate] = {}
        for c in fin:
            if c.created_s != latest:
                continue
            key = (c.person_id, c.joint)
            if key not in newest or c.t_release_s > newest[key].t_release_s:
                newest[key] = c
        return list(newest.values())


class UadNoSpatialPlanner(UadPlanner):
    """``uad-nospatial`` (Ours-NoSpatial): every surviving trajectory but R(t) ≡ 0 — the
    predictions are taken as exact; only the safety radius R_s remains. Everything
    else as ``uad``."""

    name = "uad-nospatial"
    spatial = False
