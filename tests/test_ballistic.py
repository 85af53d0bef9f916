"""Eq. 2 (threat.ballistic) against independent computations, and the inlined copies
of eq. 2 / eq. 3 (threat set, risk kernel, cost integrand) against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dodgelab.config import ThreatConfig
from dodgelab.planning.costs import sample, threat_integrand
from dodgelab.threat.ballistic import predict, predict_velocity, survival_time
from dodgelab.threat.ivory import ThreatSet, _min_margin, radius

G = 9.81


def _rng_state(rng: np.random.Generator, L: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-3, 3, (L, 3)) + [0, 0, 3.0], rng.uniform(-6, 6, (L, 3))


def test_predict_is_constant_acceleration_motion() -> None:
    # independent: central differences (exact for a quadratic in t, up to rounding)
    rng = np.random.default_rng(1)
    p0, v0 = _rng_state(rng, 5)
    t = rng.uniform(0.0, 1.5, 5)
    h = 1e-3
    fd1 = (predict(p0, v0, t + h, G) - predict(p0, v0, t - h, G)) / (2 * h)
    np.testing.assert_allclose(fd1, predict_velocity(v0, t, G), atol=1e-9)
    fd2 = (predict(p0, v0, t + h, G) - 2 * predict(p0, v0, t, G)
           + predict(p0, v0, t - h, G)) / h**2
    np.testing.assert_allclose(fd2, np.broadcast_to([0.0, 0.0, -G], fd2.shape), atol=1e-5)
    np.testing.assert_array_equal(predict(p0, v0, 0.0, G), p0)
    np.testing.assert_array_equal(predict_velocity(v0, 0.0, G), v0)


def test_predict_broadcasts_one_state_over_times() -> None:
    p0, v0 = np.array([1.0, 2.0, 3.0]), np.array([-6.0, 0.5, 2.0])
    t = np.array([0.0, 0.25, 0.5])
    p = predict(p0, v0, t, G)
    assert p.shape == (3, 3)
    for i, ti in enumerate(t):  # scalar formula, written out per component
        assert p[i, 0] == pytest.approx(1.0 - 6.0 * ti, abs=1e-15)
        assert p[i, 1] == pytest.approx(2.0 + 0.5 * ti, abs=1e-15)
        assert p[i, 2] == pytest.approx(3.0 + 2.0 * ti - 0.5 * G * ti * ti, abs=1e-14)


def test_survival_time_is_the_later_floor_root() -> None:
    rng = np.random.default_rng(2)
    p0, v0 = _rng_state(rng, 20)
    ts = survival_time(p0, v0, 0.0, G, horizon=50.0)
    for i in range(20):
        roots = np.roots([-0.5 * G, v0[i, 2], p0[i, 2]])  # numpy's companion-matrix roots
        assert ts[i] == pytest.approx(float(np.max(roots.real)), rel=1e-9)
        assert predict(p0[i], v0[i], ts[i], G)[2] == pytest.approx(0.0, abs=1e-9)
    assert survival_time(p0, v0, 0.0, G, horizon=0.1).max() == 0.1


def _threats(rng: np.random.Generator, L: int, spatial: bool = True) -> ThreatSet:
    p0, v0 = _rng_state(rng, L)
    cfg = ThreatConfig()
    return ThreatSet(t_p=1.0, dt=rng.uniform(0.0, 0.3, L), p0=p0, v0=v0,
                     Ts=rng.uniform(0.5, 1.2, L),
                     alpha=cfg.alpha if spatial else 0.0, beta=cfg.beta if spatial else 0.0,
                     gamma=cfg.gamma if spatial else 0.0, R_s=cfg.safety_radius_m,
                     gravity=G)


def test_threat_set_state_is_eq2() -> None:
    ts = _threats(np.random.default_rng(3), 4)
    theta = np.random.default_rng(4).uniform(0, 1, (7, 4))
    p, v = ts.state(theta)
    assert p.shape == v.shape == (3, 7, 4)
    for l in range(4):
        np.testing.assert_array_equal(p[:, :, l].T, predict(ts.p0[l], ts.v0[l], theta[:, l], G))
        np.testing.assert_array_equal(v[:, :, l].T, predict_velocity(ts.v0[l], theta[:, l], G))


def test_risk_kernel_inlines_eq2_and_eq3() -> None:
    rng = np.random.default_rng(5)
    ts = _threats(rng, 3)
    rel = np.linspace(0.0, 1.0, 40)
    pu = np.ascontiguousarray(rng.uniform(-2, 2, (40, 3)) + [0, 0, 2.0])
    coef = np.array([ts.alpha, ts.beta, ts.gamma, ts.R_s, G])
    m, i, l = _min_margin(pu, rel, ts.p0, ts.v0, ts.dt, ts.Ts, coef)
    best = math.inf  # brute force with the module functions
    for ii in range(40):
        for ll in range(3):
            th = rel[ii] + ts.dt[ll]
            if th > ts.Ts[ll]:
                continue
            d = pu[ii] - predict(ts.p0[ll], ts.v0[ll], th, G)
            best = min(best, float(np.sqrt(d @ d) - radius(th, ts.alpha, ts.beta, ts.gamma)
                                   - ts.R_s))
    assert m == pytest.approx(best, abs=1e-12)


def test_cost_integrand_inlines_eq2_and_eq3() -> None:
    # J_d's per-sample value: [max(0, R(θ) + R_s − ‖p_UAV − p_pro(θ)‖)]² summed over threats
    rng = np.random.default_rng(6)
    ts = _threats(rng, 3)
    M, K = 3, 8
    coeffs = rng.normal(0, 0.4, (M, 6, 3))
    coeffs[:, 0] += [0.0, 0.0, 2.5]
    T = np.full(M, 0.3)
    smp = sample(coeffs, T, K)
    tau, pos = smp.tau.reshape(-1), smp.x[0].reshape(-1, 3)
    p0 = ts.p0.copy()
    for l, s in enumerate((3, 11, 20)):  # aim each threat 0.1 m off one sample
        th = tau[s] + ts.dt[l]
        p0[l] = pos[s] + 0.1 - ts.v0[l] * th + [0.0, 0.0, 0.5 * G * th * th]
    ts = ThreatSet(t_p=ts.t_p, dt=ts.dt, p0=p0, v0=ts.v0, Ts=np.full(3, 2.0), alpha=ts.alpha,
                   beta=ts.beta, gamma=ts.gamma, R_s=ts.R_s, gravity=G)
    got = threat_integrand(smp, ts, 1.0, 0.0, 1e-3).P.reshape(-1)
    want = np.zeros_like(got)
    for s in range(tau.size):
        for l in range(ts.L):
            th = tau[s] + ts.dt[l]
            if th > ts.Ts[l]:
                continue
            d = pos[s] - predict(ts.p0[l], ts.v0[l], th, G)
            h = radius(th, ts.alpha, ts.beta, ts.gamma) + ts.R_s - math.sqrt(d @ d)
            want[s] += max(h, 0.0) ** 2
    assert want.max() > 0  # the trajectory does meet an envelope
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
