"""Benchmarks of one UAD replan: M = 5 pieces, K = 16, L = 40 candidates.

Scenario: a UAV hovering at (0, 0, 1.5) m; a throw from 4.5 m away aimed at it at
about 6 m/s. PAPT-like candidates: 40 releases over the last 0.2 s, each with its
own release state along the arm's arc, produced by 30 Hz perception steps.
``uad_replan_cold`` solves from the straight-escape guesses; ``uad_replan_warm``
from the plan (with its L-BFGS memory and risk margin, as ``UadPlanner.plan`` passes
them) made one perception step (1/30 s) earlier.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark, time_calls
from dodgelab.config import PlanningConfig, ThreatConfig
from dodgelab.planning.uad import UadPlanner
from dodgelab.threat.ivory import ThreatSet
from dodgelab.types import ReleaseCandidate, UavState

UAV_P = np.array([0.0, 0.0, 1.5])
G = 9.81


def throw_candidates(t_p: float, L: int = 40, seed: int = 0) -> list[ReleaseCandidate]:
    """L release candidates over [t_p − 0.2, t_p − 0.005], aimed at the hovering UAV."""
    rng = np.random.default_rng(seed)
    out = []
    for i, t_l in enumerate(np.linspace(t_p - 0.2, t_p - 0.005, L)):
        p0 = np.array([4.5, 0.3, 1.7]) + rng.normal(0.0, 0.05, 3)
        target = UAV_P + rng.normal(0.0, 0.08, 3)
        tf = 0.75 + rng.normal(0.0, 0.03)  # flight time to the UAV
        v0 = (target - p0 - 0.5 * np.array([0.0, 0.0, -G]) * tf**2) / tf
        Ts = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * G * p0[2])) / G  # until z = 0
        created = t_l + (1.0 / 30.0) * (1 + i % 2)
        out.append(ReleaseCandidate(float(t_l), p0, v0, float(Ts), float(min(created, t_p))))
    return out


def _setup() -> tuple[UadPlanner, UavState, list[ReleaseCandidate], float]:
    planner = UadPlanner(PlanningConfig(), ThreatConfig())
    t_p = 10.0
    state = UavState(t_p, UAV_P.copy(), np.zeros(3), np.zeros(3))
    return planner, state, throw_candidates(t_p), t_p


def _report(timing: dict[str, Any], evals: list[int]) -> dict[str, Any]:
    e = float(np.mean(evals))
    timing["evals_per_solve"] = e
    timing["ms_per_eval"] = timing["p50_ms"] / e if e else float("nan")
    return timing


@benchmark("uad_replan_cold")
def bench_cold(ctx: BenchContext) -> dict[str, Any]:
    """One cold UAD solve (straight-escape initial guess) against 40 candidates."""
    planner, state, cands, t_p = _setup()
    ts = ThreatSet.build(cands, t_p, planner.threat)
    evals: list[int] = []

    def run() -> None:
        evals.append(planner.solve(t_p, state, ts, UAV_P, warm=None).n_evals)

    out = time_calls(run, n=5 if ctx.quick else 40)
    return _report(out, evals)


@benchmark("uad_replan_warm")
def bench_warm(ctx: BenchContext) -> dict[str, Any]:
    """One UAD replan warm-started from the plan of the previous perception step."""
    planner, state, cands, t_p = _setup()
    t_prev = t_p - 1.0 / 30.0
    res = planner.solve(t_prev, UavState(t_prev, UAV_P.copy(), np.zeros(3), np.zeros(3)),
                        ThreatSet.build(cands, t_prev, planner.threat), UAV_P)
    prev = res.trajectory
    assert prev is not None
    s = UavState(t_p, prev.evaluate(t_p, 0), prev.evaluate(t_p, 1), prev.evaluate(t_p, 2))
    ts = ThreatSet.build(cands, t_p, planner.threat)
    evals: list[int] = []

    def run() -> None:
        evals.append(planner.solve(t_p, s, ts, UAV_P, warm=prev, memory=res.memory,
                                   prev_margin=res.margin_m).n_evals)

    out = time_calls(run, n=5 if ctx.quick else 40)
    return _report(out, evals)


def _objective_at_solution() -> tuple[Any, np.ndarray]:
    """The UAD objective of the cold bench problem and the point its solve ended at."""
    import dataclasses

    from dodgelab.planning.uad import UadObjective

    planner, state, cands, t_p = _setup()
    ts = ThreatSet.build(cands, t_p, planner.threat)
    res = planner.solve(t_p, state, ts, UAV_P, warm=None)
    traj = res.trajectory
    assert traj is not None
    c = planner.planning
    head = np.stack([state.p, state.v, state.a])
    tail = np.stack([UAV_P, np.zeros(3), np.zeros(3)])
    T_cover = float(min(c.horizon_s, np.max(ts.Ts - ts.dt)))
    inflated = dataclasses.replace(ts, R_s=ts.R_s + c.clearance_margin_m)
    obj = UadObjective(head, tail, c.pieces, inflated, c, [], T_cover,
                       max(c.horizon_s, T_cover))
    ends = traj.t0 + np.cumsum(traj.T)
    return obj, obj.join(traj.evaluate(ends[:-1]), traj.T)


@benchmark("uad_eval")
def bench_uad_eval(ctx: BenchContext) -> dict[str, Any]:
    """One cost + gradient of eq. 6 (M = 5, K = 16, L = 40), compiled kernel; the numpy
    reference path for comparison (``ratio_numpy`` = its time / the kernel's)."""
    obj, x = _objective_at_solution()
    n = 200 if ctx.quick else 2000
    out = time_calls(lambda: obj(x), n=n, warmup=5)
    ref = time_calls(lambda: obj.reference(x), n=max(5, n // 50), warmup=1)
    out["us_per_eval"] = round(out["p50_ms"] * 1e3, 2)
    out["numpy_us_per_eval"] = round(ref["p50_ms"] * 1e3, 1)
    out["ratio_numpy"] = round(ref["p50_ms"] / out["p50_ms"], 1)
    return out


@benchmark("minco_solve")
def bench_minco_solve(ctx: BenchContext) -> dict[str, Any]:
    """MINCO (M = 5): one ``set`` (banded LU + solve for the coefficients) and one
    ``propagate`` (adjoint solve for the gradient), as the planner calls them."""
    from dodgelab.planning.minco import Minco

    obj, x = _objective_at_solution()
    q, T = obj.split(x)
    m = Minco(obj.minco.head, obj.minco.tail)
    m.set(q, T)
    dc, dT = m.energy_partials()
    n = 500 if ctx.quick else 5000
    out = time_calls(lambda: m.set(q, T), n=n, warmup=5)
    prop = time_calls(lambda: m.propagate(dc, dT), n=n, warmup=5)
    out["us_set"] = round(out["p50_ms"] * 1e3, 2)
    out["us_propagate"] = round(prop["p50_ms"] * 1e3, 2)
    return out
