"""Ivory radius, surviving set (eq. 7) and the risk test."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.config import ThreatConfig
from dodgelab.planning.trajectory import Trajectory
from dodgelab.threat.ivory import (
    ThreatSet,
    assess_risk,
    ivory_radius,
    ivory_radius_rate,
    risk_of,
    surviving,
)
from dodgelab.types import ReleaseCandidate

CFG = ThreatConfig(alpha=0.5, beta=0.3, gamma=0.1, safety_radius_m=0.25)


def cand(t_l: float, Ts: float = 1.0, p0=(4.0, 0.0, 1.5), v0=(-6.0, 0.0, 0.0),
         created: float = 0.0) -> ReleaseCandidate:
    return ReleaseCandidate(t_l, np.array(p0, float), np.array(v0, float), Ts, created)


def test_radius_is_the_quadratic() -> None:
    th = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(ivory_radius(th, CFG), [0.1, 0.5 * 0.25 + 0.15 + 0.1, 0.9])
    np.testing.assert_allclose(ivory_radius_rate(th, CFG), [0.3, 0.8, 1.3])


def test_surviving_set_is_strict_on_both_ends() -> None:
    cs = [cand(1.0), cand(0.0, Ts=1.0), cand(0.2), cand(-2.0), cand(0.5, Ts=0.6)]
    live = surviving(cs, 1.0)
    assert [c.t_release_s for c in live] == [0.2, 0.5]  # t_l == t_p and t_l+T_s == t_p excluded
    nan = cand(0.5)
    nan = ReleaseCandidate(0.5, np.array([np.nan, 0, 0]), nan.v0, 1.0, 0.0)
    assert surviving([nan], 1.0) == []


def test_threat_set_state_is_ballistic() -> None:
    c = cand(0.1, v0=(-6.0, 1.0, 3.0))
    ts = ThreatSet.build([c], 0.4, CFG)
    assert ts.dt[0] == pytest.approx(0.3)
    p, v = ts.state(np.array([[0.5]]))
    np.testing.assert_allclose(p[:, 0, 0], [4 - 3.0, 0.5, 1.5 + 1.5 - 0.5 * CFG.gravity * 0.25])
    np.testing.assert_allclose(v[:, 0, 0], [-6.0, 1.0, 3.0 - CFG.gravity * 0.5])


def test_position_risk_inside_and_outside_the_grown_envelope() -> None:
    # straight-line candidate along x at 6 m/s (v0 z compensates nothing: use g=0 here)
    cfg = ThreatConfig(alpha=0.5, beta=0.3, gamma=0.1, safety_radius_m=0.25, gravity=0.0)
    c = cand(0.0, Ts=1.2)
    # at θ = 4/6 s the ball passes x = 0 with R = 0.5·0.444 + 0.2 + 0.1 = 0.522
    R = 0.5 * (4 / 6) ** 2 + 0.3 * (4 / 6) + 0.1
    inside = assess_risk(0.05, [c], cfg, position=np.array([0.0, R + 0.25 - 0.03, 1.5]))
    outside = assess_risk(0.05, [c], cfg, position=np.array([0.0, R + 0.25 + 0.03, 1.5]))
    assert inside.at_risk and not outside.at_risk
    th = np.linspace(0.05, 1.2, 200001)  # independent dense minimum over the flight
    y = R + 0.25 + 0.03
    true = np.min(np.hypot(4 - 6 * th, y) - (0.5 * th**2 + 0.3 * th + 0.1) - 0.25)
    assert outside.margin_m == pytest.approx(true, abs=5e-3)  # 20 ms sampling
    # Ours-NoSpatial's view: only R_s counts
    assert not assess_risk(0.05, [c], cfg, position=np.array([0, 0.3, 1.5]), spatial=False).at_risk
    assert assess_risk(0.05, [c], cfg, position=np.array([0, 0.2, 1.5]), spatial=False).at_risk


def test_plan_risk_uses_matched_times() -> None:
    cfg = ThreatConfig(gravity=0.0)
    c = cand(0.0, Ts=1.2)
    # a plan that stays on the path but only after the ball has passed is safe
    late = Trajectory(0.0, np.array([2.0]), np.zeros((1, 6, 3)))
    late.coeffs[0, 0] = [3.5, 0.0, 1.5]  # sits at x = 3.5 while the ball is past it
    r = assess_risk(0.3, [c], cfg, plan=late.evaluate)
    assert not r.at_risk  # at t ≥ 0.3 the ball is already at x ≤ 2.2
    early = Trajectory(0.0, np.array([2.0]), np.zeros((1, 6, 3)))
    early.coeffs[0, 0] = [1.0, 0.0, 1.5]
    r2 = assess_risk(0.3, [c], cfg, plan=early.evaluate)
    assert r2.at_risk and r2.threat == 0 and r2.t_abs == pytest.approx(0.5, abs=0.03)


def test_no_threats_no_risk() -> None:
    r = assess_risk(5.0, [cand(0.0)], CFG, position=np.zeros(3))
    assert not r.at_risk and r.margin_m == float("inf")


def test_risk_margin_matches_a_brute_force_loop_far_from_the_origin() -> None:
    """The dot-product risk test against a direct loop over the same time grid, with
    world coordinates 40 m from the origin (no cancellation) and a moving plan."""
    rng = np.random.default_rng(3)
    cfg = ThreatConfig()
    off = np.array([40.0, -25.0, 0.0])
    cands = [ReleaseCandidate(-rng.uniform(0.0, 0.3), off + rng.normal([4, 0, 1.6], 0.2),
                              rng.normal([-6, 0, 2], 0.5), rng.uniform(0.6, 1.0), 0.0)
             for _ in range(7)]
    c3 = rng.normal(0, 0.5, (3, 3))

    def plan(t):
        t = np.asarray(t, float)[:, None]
        return off + np.array([0, 0, 1.5]) + c3[0] * t + c3[1] * t**2 + c3[2] * t**3

    ts = ThreatSet.build(cands, 0.0, cfg)
    risk = risk_of(ts, cfg.risk_check_dt_s, plan=plan)
    horizon = max(c.t_release_s + c.survival_s for c in cands)
    n = max(2, int(np.ceil(horizon / cfg.risk_check_dt_s)) + 1)
    best = (np.inf, None, None)
    for t in np.linspace(0.0, horizon, n):
        pu = plan(np.array([t]))[0]
        for i, c in enumerate(c for c in cands if c.t_release_s < 0.0 < c.t_release_s
                              + c.survival_s):
            th = t - c.t_release_s
            if th > c.survival_s:
                continue
            pp = c.p0 + c.v0 * th + 0.5 * np.array([0, 0, -cfg.gravity]) * th**2
            m = np.linalg.norm(pu - pp) - (cfg.alpha * th**2 + cfg.beta * th + cfg.gamma
                                           + cfg.safety_radius_m)
            if m < best[0]:
                best = (m, i, t)
    assert risk.margin_m == pytest.approx(best[0], abs=1e-9)
    assert risk.threat == best[1] and risk.t_abs == pytest.approx(best[2])
    assert risk.at_risk == (best[0] < 0)


def test_build_matches_the_per_candidate_filter() -> None:
    """The one-pass ThreatSet.build keeps exactly what surviving() keeps, with
    malformed, non-finite, not-yet-released and landed candidates mixed in."""
    cfg = ThreatConfig()
    ok = [ReleaseCandidate(-0.1 * k, np.array([4.0, 0.1 * k, 1.6]), np.array([-6.0, 0, 2]),
                           0.8, 0.0) for k in range(1, 5)]
    odd = [ReleaseCandidate(-0.1, np.array([np.nan, 0, 1]), np.array([-6.0, 0, 2]), 0.8, 0.0),
           ReleaseCandidate(0.2, np.array([4.0, 0, 1]), np.array([-6.0, 0, 2]), 0.8, 0.0),
           ReleaseCandidate(-2.0, np.array([4.0, 0, 1]), np.array([-6.0, 0, 2]), 0.8, 0.0),
           ReleaseCandidate(-0.1, np.array([4.0, 0, 1]), np.array([-6.0, 0, 2]), -1.0, 0.0)]
    bad_shape = ReleaseCandidate(-0.1, np.array([4.0, 0.0]), np.array([-6.0, 0, 2]), 0.8, 0.0)
    for cands in (ok + odd, odd[:2] + ok + [bad_shape] + odd[2:]):
        ts = ThreatSet.build(cands, 0.0, cfg)
        want = surviving(cands, 0.0)
        assert ts.L == len(want) == 4
        np.testing.assert_array_equal(ts.dt, [0.0 - c.t_release_s for c in want])
        np.testing.assert_array_equal(ts.p0, [c.p0 for c in want])
        np.testing.assert_array_equal(ts.Ts, [c.survival_s for c in want])
