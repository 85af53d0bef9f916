"""Planners: the uad dodge, how the ablations differ, degenerate inputs, the registry."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.config import Config, PlanningConfig, ThreatConfig
from dodgelab.errors import DodgelabError
from dodgelab.planning import registry
from dodgelab.planning.registry import UnknownPlannerError, available, get_planner
from dodgelab.planning.trajectory import Trajectory
from dodgelab.planning.uad import UadNoSpatialPlanner, UadNoTemporalPlanner, UadPlanner
from dodgelab.threat.ivory import ThreatSet
from dodgelab.types import ReleaseCandidate, UavState

G = 9.81
UAV = np.array([0.0, 0.0, 1.5])
HOVER = UavState(0.0, UAV, np.zeros(3), np.zeros(3))
# Soft penalties (eq. 8 is a squared hinge) leave a residual overlap at the optimum;
# the planner plans against R + R_s + 5 cm (PlanningConfig.clearance_margin_m) so the
# finely sampled plan clears R + R_s; 1 cm is what we allow beyond that for the gaps
# between the K samples per piece the cost sees (a 6 m/s ball moves 18 cm per 30 ms).
CLEARANCE_TOL_M = 0.01
LIMIT_TOL = 0.02  # smoothed-L1 limits: μ = 1e-2 on ‖v‖² − v_max² allows < 0.1% overshoot


# The constructed dodges below were laid out for the envelope R = 0.5 t^2 + 0.3 t + 0.1,
# where a full clearance of R + R_s is reachable within the UAV's limits; the default
# alpha, beta, gamma are calibrated separately (config.py) and make some unreachable.
THREAT = ThreatConfig(alpha=0.5, beta=0.3, gamma=0.1)


def throw(t_l: float, target=UAV, p0=(4.5, 0.0, 1.6), tf: float = 0.75,
          created: float | None = None) -> ReleaseCandidate:
    """A ballistic candidate released at t_l that reaches ``target`` tf seconds later."""
    p0 = np.array(p0, float)
    v0 = (np.asarray(target, float) - p0 - 0.5 * np.array([0, 0, -G]) * tf**2) / tf
    Ts = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * G * p0[2])) / G
    return ReleaseCandidate(t_l, p0, v0, float(Ts), t_l if created is None else created)


def margins(traj: Trajectory, cands: list[ReleaseCandidate], t: float,
            spatial: bool = True, threat: ThreatConfig | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Finely sampled ‖p − p_pro‖ − (R + R_s) and ‖p − p_pro‖ − R_s while in flight."""
    ts = ThreatSet.build(cands, t, threat or ThreatConfig(), spatial=spatial)
    tt = np.arange(t, t + np.max(ts.Ts - ts.dt), 0.001)
    p = traj.evaluate(tt)
    th = (tt - t)[:, None] + ts.dt
    pp, _ = ts.state(th)
    dist = np.sqrt(np.sum((p.T[:, :, None] - pp) ** 2, axis=0))
    alive = th <= ts.Ts
    return (np.where(alive, dist - ts.radius(th) - ts.R_s, np.inf),
            np.where(alive, dist - ts.R_s, np.inf))


def test_uad_dodges_one_surviving_trajectory() -> None:
    cands = [throw(-0.05)]
    hover = Trajectory(0.0, np.array([3.0]), np.zeros((1, 6, 3)))
    hover.coeffs[0, 0] = UAV
    assert margins(hover, cands, 0.0)[0].min() < -0.5  # staying put would be hit
    pl = UadPlanner(threat=THREAT)
    traj = pl.plan(0.0, HOVER, cands, UAV)
    assert traj is not None and traj.t0 == 0.0
    env, rs = margins(traj, cands, 0.0, threat=THREAT)
    assert env.min() >= -CLEARANCE_TOL_M
    assert rs.min() >= 0.0
    cfg = pl.planning
    _, p, v, a = traj.sample(0.002)
    assert np.linalg.norm(v, axis=1).max() <= cfg.v_max * (1 + LIMIT_TOL)
    assert np.linalg.norm(a, axis=1).max() <= cfg.a_max * (1 + LIMIT_TOL)
    np.testing.assert_allclose(p[0], UAV, atol=1e-9)
    np.testing.assert_allclose(p[-1], UAV, atol=1e-9)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-9)
    assert traj.duration >= ThreatSet.build(cands, 0.0, ThreatConfig()).Ts[0] - 0.05 - 0.02
    # the plan now clears every envelope: the next call keeps it
    assert pl.plan(1.0 / 30, UavState(1.0 / 30, traj.evaluate(1.0 / 30), traj.evaluate(
        1.0 / 30, 1), traj.evaluate(1.0 / 30, 2)), cands, UAV) is None


def test_ablations_select_threats_as_defined() -> None:
    t = 0.0
    a = throw(-0.15, created=-0.10)            # older step, surviving
    b = throw(-0.06, created=-0.033)           # latest step
    c = throw(-0.04, created=-0.033, tf=0.7)   # latest step
    dead = throw(-3.0, created=-0.033)         # latest step but landed long ago
    nan = ReleaseCandidate(-0.05, np.array([np.nan, 0, 1]), np.ones(3), 1.0, 0.5)
    cands = [a, b, c, dead, nan]
    cfg = ThreatConfig()
    full = UadPlanner().threat_set(t, cands)
    assert sorted(full.dt.round(6)) == [0.04, 0.06, 0.15]
    assert (full.alpha, full.beta, full.gamma) == (cfg.alpha, cfg.beta, cfg.gamma)
    nt = UadNoTemporalPlanner().threat_set(t, cands)
    # only created_s == latest (-0.033), and of those the newest release instant (c)
    assert sorted(nt.dt.round(6)) == [0.04]
    assert (nt.alpha, nt.beta, nt.gamma) == (cfg.alpha, cfg.beta, cfg.gamma)
    ns = UadNoSpatialPlanner().threat_set(t, cands)
    np.testing.assert_array_equal(np.sort(ns.dt), np.sort(full.dt))
    assert (ns.alpha, ns.beta, ns.gamma) == (0.0, 0.0, 0.0) and ns.R_s == cfg.safety_radius_m


@pytest.mark.parametrize("cls", [UadPlanner, UadNoTemporalPlanner, UadNoSpatialPlanner])
def test_plan_optimises_against_the_variants_threat_set(cls, monkeypatch) -> None:
    cands = [throw(-0.15, created=-0.1), throw(-0.05, created=0.0)]
    seen = {}
    pl = cls()
    real = pl.solve

    def spy(t, s, ts, goal, warm=None, memory=None, **kw):
        seen["ts"] = ts
        return real(t, s, ts, goal, warm, memory, **kw)

    monkeypatch.setattr(pl, "solve", spy)
    assert pl.plan(0.0, HOVER, cands, UAV) is not None
    ts = seen["ts"]
    want = pl.threat_set(0.0, cands)
    np.testing.assert_array_equal(ts.dt, want.dt)
    assert ts.L == ts.dt.size == len(want.dt)
    assert len(want.dt) == (1 if cls is UadNoTemporalPlanner else 2)
    assert (ts.alpha == 0.0) == (cls is UadNoSpatialPlanner)


def test_notemporal_ignores_an_older_step_and_nospatial_the_radius() -> None:
    # only an older step's candidate is aimed at the UAV; the latest one misses by 3 m
    old = throw(-0.1, created=-0.1)
    miss = throw(-0.02, target=UAV + [0, 3.0, 0], created=0.0)
    assert UadPlanner(threat=THREAT).plan(0.0, HOVER, [old, miss], UAV) is not None
    assert UadNoTemporalPlanner(threat=THREAT).plan(0.0, HOVER, [old, miss], UAV) is None
    # a candidate passing 0.35 m away: outside R_s (0.25) but inside R(t) + R_s
    near = throw(-0.05, target=UAV + [0, 0.35, 0])
    assert UadNoSpatialPlanner(threat=THREAT).plan(0.0, HOVER, [near], UAV) is None
    traj = UadPlanner(threat=THREAT).plan(0.0, HOVER, [near], UAV)
    assert traj is not None
    assert margins(traj, [near], 0.0, threat=THREAT)[0].min() >= -CLEARANCE_TOL_M


def test_nospatial_plan_clears_rs_only() -> None:
    cands = [throw(-0.05)]
    traj = UadNoSpatialPlanner().plan(0.0, HOVER, cands, UAV)
    assert traj is not None
    env, rs = margins(traj, cands, 0.0)
    assert rs.min() >= -CLEARANCE_TOL_M
    assert env.min() < 0.0  # it ignored the ivory radius, so the full envelope is cut


def test_degenerate_inputs_have_defined_outcomes() -> None:
    pl = UadPlanner()
    assert pl.plan(0.0, HOVER, [], UAV) is None  # no threats
    assert pl.plan(5.0, HOVER, [throw(0.0)], UAV) is None  # landed long ago
    assert pl.plan(0.0, HOVER, [throw(1.0)], UAV) is None  # not released yet
    nan_state = UavState(0.0, np.array([np.nan, 0, 1.5]), np.zeros(3), np.zeros(3))
    assert pl.plan(0.0, nan_state, [throw(-0.05)], UAV) is None
    assert pl.plan(0.0, HOVER, [throw(-0.05)], np.array([np.nan, 0, 0])) is None
    bad = ReleaseCandidate(-0.05, np.array([4.0, 0, 1.5]), np.array([np.inf, 0, 0]), 1.0, 0.0)
    assert pl.plan(0.0, HOVER, [bad], UAV) is None
    # a start state far beyond the limits still gives a finite plan, and no exception
    fast = UavState(0.0, UAV, np.array([0.0, 8.0, 0.0]), np.array([0.0, 0.0, 30.0]))
    traj = UadPlanner().plan(0.0, fast, [throw(-0.05)], UAV)
    assert traj is not None and np.all(np.isfinite(traj.coeffs))
    np.testing.assert_allclose(traj.evaluate(0.0, 1), [0.0, 8.0, 0.0], atol=1e-9)
    # the hover planner never dodges
    assert get_planner("hover").plan(0.0, HOVER, [throw(-0.05)], UAV) is None


def test_warm_start_resumes_the_current_plan() -> None:
    cands = [throw(-0.05)]
    pl = UadPlanner(threat=THREAT)
    first = pl.plan(0.0, HOVER, cands, UAV)
    assert first is not None
    t = 0.1
    q, T = pl._warm_guess(t, first, 5, 0.5)
    assert T.sum() == pytest.approx(first.t_end - t)
    np.testing.assert_allclose(q, first.evaluate(t + np.cumsum(T)[:-1]), atol=1e-12)
    # a new throw from the other side, aimed where the plan will be, makes it unsafe
    t = 0.35
    s = UavState(t, first.evaluate(t), first.evaluate(t, 1), first.evaluate(t, 2))
    other = throw(0.3, target=first.evaluate(1.2), p0=(-4.0, 1.0, 1.6), tf=0.9)
    assert margins(first, cands + [other], t, threat=THREAT)[0].min() < 0
    second = pl.plan(t, s, cands + [other], UAV)
    assert second is not None and second.t0 == t
    np.testing.assert_allclose(second.evaluate(t), s.p, atol=1e-9)
    assert margins(second, cands + [other], t, threat=THREAT)[0].min() >= -CLEARANCE_TOL_M


def test_trajectory_object() -> None:
    c = np.zeros((2, 6, 3))
    c[0, 1] = [1.0, 0, 0]  # x = t on the first piece
    c[1, 0] = [2.0, 0, 0]
    traj = Trajectory(10.0, np.array([2.0, 1.0]), c)
    assert traj.duration == 3.0 and traj.t_end == 13.0
    np.testing.assert_allclose(traj.evaluate([9.0, 11.0, 12.5, 20.0])[:, 0], [0, 1, 2, 2])
    t, p, v, a = traj.sample(0.5)
    assert t[0] == 10.0 and t[-1] == 13.0 and p.shape == v.shape == a.shape == (7, 3)


def test_registry_names_strings_and_entry_points(monkeypatch) -> None:
    assert {"uad", "uad-notemporal", "uad-nospatial", "hover"} <= set(available())
    cfg = Config(planning=PlanningConfig(pieces=4))
    for name, cls in [("uad", UadPlanner), ("uad-notemporal", UadNoTemporalPlanner),
                      ("uad-nospatial", UadNoSpatialPlanner)]:
        pl = get_planner(name, cfg)
        assert type(pl) is cls and pl.name == name and pl.planning.pieces == 4
        assert isinstance(pl, registry.Planner)
    assert type(get_planner("dodgelab.planning.uad:UadNoSpatialPlanner")) is UadNoSpatialPlanner

    class Plugin:
        name = "plugin"

        def __init__(self, config):
            self.config = config

        def reset(self):
            pass

        def plan(self, t, uav_state, threats, goal):
            return None

    monkeypatch.setattr(registry, "_entry_points", lambda: {"plugin": lambda: Plugin})
    assert "plugin" in available()
    assert get_planner("plugin", cfg).config is cfg
    for bad in ("nope", "dodgelab.nothing:X", "dodgelab.planning.uad:Nope"):
        with pytest.raises(UnknownPlannerError) as err:
            get_planner(bad)
        assert isinstance(err.value, DodgelabError)


@pytest.mark.parametrize("M", [1, 2, 3])
def test_few_pieces_still_plan(M: int) -> None:
    pl = UadPlanner(PlanningConfig(pieces=M))
    traj = pl.plan(0.0, HOVER, [throw(-0.05)], UAV)
    assert traj is not None and traj.T.shape == (M,) and np.all(np.isfinite(traj.coeffs))
    np.testing.assert_allclose(traj.evaluate(traj.t_end), UAV, atol=1e-9)


def test_static_obstacles_from_config_are_avoided() -> None:
    from dodgelab.planning.costs import signed_distance
    from dodgelab.planning.uad import obstacles_from_config

    # a ceiling just above the UAV and a pillar on one side
    items = [{"type": "sphere", "center": [0.0, 1.0, 1.5], "radius": 0.3},
             {"type": "box", "lo": [-2.0, -2.0, 2.1], "hi": [2.0, 2.0, 2.5]}]
    obs = obstacles_from_config(items)
    assert [type(o).__name__ for o in obs] == ["Sphere", "Box"]
    cands = [throw(-0.05)]
    # an envelope small enough that a dodge between the pillar and the ceiling exists
    # (the geometry was laid out for beta = 0.3 m/s; the default is tuned separately)
    thr = THREAT
    free = UadPlanner(threat=thr).plan(0.0, HOVER, cands, UAV)
    assert free is not None
    cfg = PlanningConfig(obstacles=items)
    assert signed_distance(free.sample(0.002)[1], obs[1])[0].min() < cfg.obstacle_clearance_m
    pl = UadPlanner(cfg, thr)
    assert len(pl.obstacles) == 2
    traj = pl.plan(0.0, HOVER, cands, UAV)
    assert traj is not None
    p = traj.sample(0.002)[1]
    for ob in obs:  # the dodge now keeps its clearance (smoothed L1: 2 cm tolerance)
        assert signed_distance(p, ob)[0].min() >= cfg.obstacle_clearance_m - 0.02
    assert margins(traj, cands, 0.0, threat=thr)[0].min() >= -CLEARANCE_TOL_M
    for bad in ([{"type": "cone"}], [{"type": "sphere", "center": [0, 0]}], ["box"]):
        with pytest.raises(DodgelabError, match="planning.obstacles"):
            obstacles_from_config(bad)


def test_cold_retry_only_when_a_new_threat_cuts_the_warm_plan() -> None:
    """A warm replan a step later against the same throw refines the plan (no cold
    retry: the same evaluations as a planner without retries); a new throw aimed at
    where the plan goes makes the warm result much worse than its parent plan, so
    the cold retry runs and finds a far safer plan than the warm start alone."""
    import dataclasses

    pl = UadPlanner(PlanningConfig(), ThreatConfig())
    never = UadPlanner(dataclasses.replace(PlanningConfig(), lbfgs_retry_max_iterations=0),
                       ThreatConfig())
    A = [throw(-0.1 + 0.01 * i) for i in range(5)]
    r0 = pl.solve(0.0, HOVER, ThreatSet.build(A, 0.0, pl.threat), UAV)
    P1 = r0.trajectory
    assert P1 is not None and np.isfinite(r0.margin_m)
    t1 = 1.0 / 30.0
    s1 = UavState(t1, P1.evaluate(t1), P1.evaluate(t1, 1), P1.evaluate(t1, 2))

    def both(cands):
        ts = ThreatSet.build(cands, t1, pl.threat)
        kw = dict(warm=P1, memory=r0.memory, prev_margin=r0.margin_m)
        return pl.solve(t1, s1, ts, UAV, **kw), never.solve(t1, s1, ts, UAV, **kw), ts

    same, same_never, ts1 = both(A)
    assert same.n_evals == same_never.n_evals
    always = UadPlanner(dataclasses.replace(PlanningConfig(), retry_every_failing_replan=True),
                        ThreatConfig())
    assert same.margin_m < 0.0  # still at risk: the retry was skipped by the rule alone
    assert always.solve(t1, s1, ts1, UAV, warm=P1, memory=r0.memory,
                        prev_margin=r0.margin_m).n_evals > same.n_evals
    assert same.margin_m > r0.margin_m - pl.planning.retry_margin_drop_m
    tgt = P1.evaluate(0.6)  # where the dodge takes the UAV
    B = [throw(t1 - 0.02 + 0.005 * i, target=tgt, p0=(-1.0, 4.0, 1.6),
               tf=0.6 - (t1 - 0.02 + 0.005 * i)) for i in range(4)]
    new, new_never, ts2 = both(A + B)
    assert new_never.margin_m < r0.margin_m - pl.planning.retry_margin_drop_m
    assert new.n_evals > new_never.n_evals
    assert new.margin_m > new_never.margin_m + 0.1
    assert new.margin_m == pytest.approx(pl._risk(new.trajectory, ts2).margin_m)
