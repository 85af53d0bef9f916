"""The UAV model and d_min scoring, against closed forms and brute force."""

from __future__ import annotations

import numpy as np

from dodgelab.config import SimConfig
from dodgelab.metrics.dodging import closest_approach, gap_at, score, uav_projectile_distance
from dodgelab.sim.uav import UavModel


def _model(**kw):
    return UavModel(np.zeros(3), np.zeros(3), np.zeros(3), SimConfig(**kw))


def test_tracks_a_constant_velocity_reference():
    m = _model()

    def ref(t):
        return np.array([1.0 * t, 0, 0]), np.array([1.0, 0, 0]), np.zeros(3)

    ts, P, V = m.run(0.0, 4.0, ref)
    assert abs(P[-1, 0] - 4.0) < 0.02 and abs(V[-1, 0] - 1.0) < 0.01
    assert np.all(np.abs(P[:, 1:]) < 1e-12)


def test_respects_acceleration_and_speed_limits():
    m = _model(uav_a_max=5.0, uav_v_max=2.0)

    def ref(t):
        return np.array([10.0, 0, 0]), np.zeros(3), np.zeros(3)  # a far step

    ts, P, V = m.run(0.0, 3.0, ref)
    acc = np.diff(V, axis=0) / np.diff(ts)[:, None]
    assert np.linalg.norm(acc, axis=1).max() <= 5.0 + 1e-9
    assert np.linalg.norm(V, axis=1).max() <= 2.0 + 1e-12


def test_first_order_lag_time_constant():
    """With the controller saturated open-loop, a follows a_cmd with time constant tau."""
    cfg = SimConfig(uav_lag_s=0.1, sim_dt_s=0.001, uav_a_max=1.0, uav_v_max=100.0)
    m = UavModel(np.zeros(3), np.zeros(3), np.zeros(3), cfg)
    far = np.array([1e6, 0, 0])
    for _ in range(100):  # 0.1 s = one time constant
        m.step(0.001, far, np.zeros(3), np.zeros(3))
    # discrete first-order response after n steps: 1 - (tau/(tau+dt))^n ~ 1 - e^-1
    expected = 1 - (0.1 / 0.101) ** 100
    assert abs(m.a[0] - expected) < 1e-9


def test_deterministic():
    def ref(t):
        return np.array([np.sin(t), np.cos(t), 0.1 * t]), np.zeros(3), np.zeros(3)

    a = _model().run(0, 2, ref)
    b = _model().run(0, 2, ref)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_closest_approach_against_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ut = np.sort(rng.uniform(0, 2, 30))
        up = np.cumsum(rng.normal(0, 0.1, (30, 3)), axis=0)
        pt = np.sort(rng.uniform(0, 2, 17))
        pp = np.cumsum(rng.normal(0, 0.2, (17, 3)), axis=0)
        d, t = closest_approach(ut, up, pt, pp)
        lo, hi = max(ut[0], pt[0]), min(ut[-1], pt[-1])
        ts = np.linspace(lo, hi, 200_001)
        a = np.stack([np.interp(ts, ut, up[:, k]) for k in range(3)], 1)
        b = np.stack([np.interp(ts, pt, pp[:, k]) for k in range(3)], 1)
        brute = np.linalg.norm(a - b, axis=1)
        assert d <= brute.min() + 1e-12
        assert brute.min() - d < 1e-4
        assert abs(ts[np.argmin(brute)] - t) < 1e-2 or abs(brute.min() - d) < 1e-9


def test_score_threshold_and_unavailable():
    ut = np.array([0.0, 1.0])
    up = np.zeros((2, 3))
    pt = np.array([0.0, 1.0])
    pp = np.array([[-1.0, 0.39, 0], [1.0, 0.39, 0]])
    s = score(ut, up, pt, pp, 0.4)
    assert s.available and abs(s.d_min_m - 0.39) < 1e-12 and s.success is False
    pp2 = pp + [0, 0.02, 0]
    assert score(ut, up, pt, pp2, 0.4).success is True
    s = score(ut, up, np.zeros(0), np.zeros((0, 3)), 0.4)
    assert not s.available and s.d_min_m is None and "no projectile" in s.reason
    t, d = uav_projectile_distance(ut, up, pt, pp)
    np.testing.assert_allclose(d, np.hypot(1.0, 0.39))


def test_gap_at_matches_a_brute_force_scan():
    rng = np.random.default_rng(3)
    ts = np.cumsum(rng.uniform(0.001, 0.2, 40))
    for t in np.concatenate([rng.uniform(ts[0], ts[-1], 200), ts]):
        holding = [b - a for a, b in zip(ts[:-1], ts[1:], strict=True) if a <= t <= b]
        assert gap_at(ts, t) == max(holding)
    assert gap_at(ts, ts[0] - 1.0) == 0.0 and gap_at(ts[:1], ts[0]) == 0.0


def test_score_flags_a_gap_at_the_closest_approach():
    ut = np.linspace(0.0, 1.0, 101)
    up = np.zeros((101, 3))
    pt = np.concatenate([np.linspace(0.0, 0.4, 41), np.linspace(0.6, 1.0, 41)])  # 0.2 s hole
    pp = np.stack([2.0 * pt - 1.0, np.full_like(pt, 0.5), np.zeros_like(pt)], 1)
    s = score(ut, up, pt, pp, 0.4, max_gap_s=0.05)
    assert abs(s.d_min_m - 0.5) < 1e-12 and abs(s.t_closest_s - 0.5) < 1e-12
    assert s.gap_flagged and abs(s.track_gap_s - 0.2) < 1e-12
    assert "projectile track" in s.reason and s.success is True
    dense = score(ut, up, ut, np.stack([2.0 * ut - 1.0, np.full_like(ut, 0.5),
                                        np.zeros_like(ut)], 1), 0.4, max_gap_s=0.05)
    assert not dense.gap_flagged and abs(dense.track_gap_s - 0.01) < 1e-12
    assert dense.reason == ""


def test_consecutive_runs_follow_the_replay_clock():
    """Many short segments (as the replay makes between frames) add up to the clock exactly."""
    m = _model()

    def ref(t):
        return np.array([1.0 * t, 0, 0]), np.array([1.0, 0, 0]), np.zeros(3)

    rng = np.random.default_rng(1)
    cuts = np.concatenate([[0.0], np.cumsum(rng.uniform(0.0005, 0.04, 200))])
    ts_all = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        ts, _P, _V = m.run(float(a), float(b), ref)
        assert len(ts) >= 1 and abs(ts[-1] - b) < 1e-12
        ts_all.append(ts)
    ts = np.concatenate(ts_all)
    assert np.all(np.diff(ts) > 0) and np.diff(ts).max() <= m.config.sim_dt_s + 1e-12
    # physics time equals clock time: the same motion as one long run
    m2 = _model()
    ts2, P2, _ = m2.run(0.0, float(cuts[-1]), ref)
    assert abs(m.p[0] - m2.p[0]) < 2e-3 and abs(ts2[-1] - cuts[-1]) < 1e-12


def test_plan_reference_in_bulk_equals_one_call_per_step() -> None:
    """The UAV model evaluates a plan once per run (batch): the same rows, and the same
    flown states, as one reference call per step."""
    import numpy as np

    from dodgelab.config import SimConfig
    from dodgelab.planning.trajectory import Trajectory
    from dodgelab.sim.replay import _PlanReference
    from dodgelab.sim.uav import UavModel

    rng = np.random.default_rng(5)
    traj = Trajectory(t0=0.3, T=np.array([0.2, 0.35, 0.1]), coeffs=rng.normal(size=(3, 6, 3)))
    ref = _PlanReference(traj)
    ts = np.concatenate([np.linspace(0.3, traj.t_end, 40), [traj.t_end + 0.01, 2.0]])
    P, V, A = ref.batch(ts)
    for i, t in enumerate(ts.tolist()):
        p, v, a = ref(t)
        assert p.tobytes() == P[i].tobytes() and v.tobytes() == V[i].tobytes()
        assert a.tobytes() == A[i].tobytes()
    runs = []
    for r in (ref, lambda t: ref(t)):  # with batch, and a plain callable without it
        m = UavModel(np.zeros(3), np.zeros(3), np.zeros(3), SimConfig())
        runs.append(m.run(0.3, 1.2, r))
    for x, y in zip(*runs, strict=True):
        assert x.tobytes() == y.tobytes()
