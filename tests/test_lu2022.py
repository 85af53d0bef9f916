"""The ``lu2022`` planner (FAPP-style avoidance of the Lu et al. 2022 baseline).

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. Checks: the analytic gradient of the whole cost against central finite
differences; a hovering UAV with a ball aimed at it plans out of the inflated clearance
at every sample (tolerance 1 mm, every 5 ms); the risk test; no threat -> no plan.
"""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.config import BaselineConfig, PlanningConfig
from dodgelab.perception.ball import BallThreat, predict_idealised
from dodgelab.planning.lu2022 import (
    Lu2022Objective,
    Lu2022Planner,
    ThreatTrack,
    active_threats,
)
from dodgelab.types import UavState

UAV = np.array([0.0, 0.0, 1.5])
G = 9.81


def aimed_threat(t0: float = 10.0, miss: float = 0.0, tf: float = 0.75) -> BallThreat:
    """A ball from 4.5 m that reaches the hovering UAV (offset by ``miss`` in y) in tf s,
    sampled as the baseline does (16 x 0.2 s), sigma growing 0.12 m/s."""
    p0 = np.array([4.5, 0.3, 1.7])
    v0 = (UAV + [0, miss, 0] - p0 - 0.5 * np.array([0, 0, -G]) * tf**2) / tf
    s = np.arange(16) * 0.2
    P, V = predict_idealised(p0, v0, s, G)
    return BallThreat(t0, 1, t0 + s, P, V, 0.002 + 0.12 * s, "idealised")


def test_gradient_matches_finite_differences():
    bl, pc = BaselineConfig(), PlanningConfig()
    th = aimed_threat()
    t0 = 10.05
    head = np.stack([UAV, [0.3, -0.2, 0.1], [0.5, 0.0, -0.3]])
    tail = np.stack([UAV, np.zeros(3), np.zeros(3)])
    M = 5
    obj = Lu2022Objective(head, tail, M, t0, [ThreatTrack.of(th)], bl, pc, 1.2, 3.0)
    rng = np.random.default_rng(4)
    q = UAV + rng.normal(0, 0.15, (M - 1, 3))  # near the ball's path: the penalty is active
    T = rng.uniform(0.25, 0.5, M)
    x = obj.join(q, T)
    f, g = obj(x)
    assert f > 0 and np.all(np.isfinite(g))
    h = 1e-6
    fd = np.array([(obj(x + h * e)[0] - obj(x - h * e)[0]) / (2 * h) for e in np.eye(len(x))])
    np.testing.assert_allclose(g, fd, rtol=2e-5, atol=1e-7 * max(1.0, np.abs(g).max()))
    # the clearance term alone is really in play at this point
    bl0 = BaselineConfig(w_c=0.0)
    f0, _ = Lu2022Objective(head, tail, M, t0, [ThreatTrack.of(th)], bl0, pc, 1.2, 3.0)(x)
    assert f - f0 > 1e-3 * f


@pytest.mark.parametrize("miss", [0.0, 0.25])
def test_hover_dodges_out_of_the_inflated_clearance(miss):
    bl, pc = BaselineConfig(), PlanningConfig()
    th = aimed_threat(miss=miss)
    planner = Lu2022Planner(bl, pc)
    t = 10.01
    state = UavState(t, UAV.copy(), np.zeros(3), np.zeros(3))
    assert planner.risk(t, UAV, None, [th])
    traj = planner.plan(t, state, [th], UAV.copy())
    assert traj is not None and planner.last is not None and planner.last.n_evals > 0
    ts = np.arange(t, th.t_s[-1], 0.005)  # every 5 ms of the prediction window
    tk = ThreatTrack.of(th)
    pb, _, sg, _, _ = tk.at(ts)
    d = np.linalg.norm(traj.evaluate(ts) - pb, axis=1)
    C = bl.clearance_m + bl.k_sigma * sg
    assert np.all(d >= C - 1e-3), float(np.min(d - C))
    np.testing.assert_allclose(traj.evaluate(t), UAV, atol=1e-9)  # starts at the UAV
    assert not planner.risk(t, None, traj.evaluate, [th])
    # speeds within the UAV limit (small overshoot of the smoothed penalty allowed)
    _, _, V, _ = traj.sample(0.01)
    assert np.linalg.norm(V, axis=1).max() <= pc.v_max * 1.05


def test_no_threat_or_no_risk_keeps_the_plan():
    planner = Lu2022Planner()
    state = UavState(10.0, UAV.copy(), np.zeros(3), np.zeros(3))
    assert planner.plan(10.0, state, [], UAV) is None
    far = aimed_threat(miss=3.0)  # passes 3 m away
    assert not planner.risk(10.01, UAV, None, [far])
    assert planner.plan(10.01, state, [far], UAV) is None and planner.last is None
    # stale threats (older than threat_hold_s) and ones not yet created are ignored
    th = aimed_threat()
    assert active_threats(10.0 + planner.bl.threat_hold_s + 0.01, [th],
                          planner.bl.threat_hold_s) == []
    assert active_threats(9.9, [th], planner.bl.threat_hold_s) == []
    newer = aimed_threat(t0=10.1)
    assert active_threats(10.2, [th, newer], 1.0) == [newer]  # latest per track


def test_repulsion_target_is_perpendicular_and_clear():
    planner = Lu2022Planner()
    th = aimed_threat()
    tk = ThreatTrack.of(th)
    e = planner.repulsion_target(10.01, UAV, [tk])
    t_close = 10.0 + 0.75
    pb, vb, sg, _, _ = tk.at(np.array([t_close]))
    move = e - UAV
    assert abs(float(move @ vb[0])) / (np.linalg.norm(move) * np.linalg.norm(vb[0])) < 0.2
    assert np.linalg.norm(move) >= planner.bl.clearance_m
