"""Every cost term's analytic gradient against central differences; J_d and J_v values
against a direct per-sample, per-threat loop; the full objective through MINCO."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.config import PlanningConfig, ThreatConfig
from dodgelab.planning import costs
from dodgelab.planning.minco import Minco
from dodgelab.planning.uad import UadObjective
from dodgelab.threat.ivory import ThreatSet
from dodgelab.types import ReleaseCandidate

K = 8
H = 1e-6
TOL = 1e-5


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


def _random_traj(seed: int, M: int = 4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    head = np.array([[0.0, 0.0, 1.5], rng.normal(0, 1, 3), rng.normal(0, 1, 3)])
    tail = np.array([[2.0, 0.5, 1.5], [0, 0, 0], [0, 0, 0]])
    q = np.linspace(head[0], tail[0], M + 1)[1:-1] + rng.normal(0, 0.3, (M - 1, 3))
    T = rng.uniform(0.2, 0.5, M)
    m = Minco(head, tail)
    m.set(q, T)
    return m.coeffs.copy(), T


def _threats(seed: int, L: int = 5, spatial: bool = True) -> ThreatSet:
    rng = np.random.default_rng(seed)
    cands = [ReleaseCandidate(-0.15 * rng.random(), np.array([3.0, 0.3 * rng.normal(), 1.6]),
                              np.array([-6.0, 0.4 * rng.normal(), 1.0]),
                              0.7 + 0.4 * rng.random(), 0.0) for _ in range(L)]
    return ThreatSet.build(cands, 0.0, ThreatConfig(), spatial=spatial)


def _check(fun, c: np.ndarray, T: np.ndarray) -> float:
    J, dc, dT = fun(c, T)
    ndc = np.zeros_like(c)
    for idx in np.ndindex(c.shape):
        e = np.zeros_like(c)
        e[idx] = H
        ndc[idx] = (fun(c + e, T)[0] - fun(c - e, T)[0]) / (2 * H)
    ndT = np.zeros_like(T)
    for i in range(T.size):
        e = np.zeros_like(T)
        e[i] = H
        ndT[i] = (fun(c, T + e)[0] - fun(c, T - e)[0]) / (2 * H)
    assert _rel(dc, ndc) < TOL
    assert _rel(dT, ndT) < TOL
    return J


OBSTACLES = [costs.Sphere(np.array([1.0, 0.4, 1.4]), 0.35),
             costs.Box(np.array([0.45, -0.2, 1.05]), np.array([1.35, 0.75, 1.85]))]
TERMS = {
    "J_s": lambda c, T, ts: costs.cost_s(c, T),
    "J_t": lambda c, T, ts: costs.cost_t(c, T),
    "J_f": lambda c, T, ts: costs.cost_f(c, T, K, 1.0, 2.0, 1e-2),
    "J_o": lambda c, T, ts: costs.cost_o(c, T, K, OBSTACLES, 0.3, 1e-2),
    "J_d": lambda c, T, ts: costs.cost_d(c, T, K, ts),
    "J_d+gap": lambda c, T, ts: costs.cost_d(c, T, K, ts, 0.5, 2.0),
    "J_v": lambda c, T, ts: costs.cost_v(c, T, K, ts, 1e-3),
    "J_c": lambda c, T, ts: costs.cost_cover(c, T, 2.0, 1.2, 1e-2),
}


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("name", list(TERMS))
def test_gradient_matches_central_differences(name: str, seed: int) -> None:
    c, T = _random_traj(seed)
    ts = _threats(seed)
    J = _check(lambda c, T: TERMS[name](c, T, ts), c, T)
    assert J > 0.0  # each random case activates the term (otherwise the check is empty)


def test_jd_jv_match_direct_loop() -> None:
    c, T = _random_traj(4)
    ts = _threats(4)
    cfg, eps, taper = ThreatConfig(), 1e-3, 0.1
    Jd = Jv = 0.0
    start = np.concatenate(([0.0], np.cumsum(T)[:-1]))
    for i in range(T.size):
        for j in range(K + 1):
            s = j / K * T[i]
            w = (0.5 if j in (0, K) else 1.0) * T[i] / K
            p = sum(c[i, k] * s**k for k in range(6))
            v = sum(k * c[i, k] * s ** (k - 1) for k in range(1, 6))
            for l in range(ts.L):
                th = start[i] + s + ts.dt[l]
                if th > ts.Ts[l]:
                    continue
                pp = ts.p0[l] + ts.v0[l] * th + 0.5 * np.array([0, 0, -cfg.gravity]) * th**2
                vp = ts.v0[l] + np.array([0, 0, -cfg.gravity]) * th
                d = p - pp
                R = cfg.alpha * th**2 + cfg.beta * th + cfg.gamma
                Jd += w * max(0.0, R + cfg.safety_radius_m - np.linalg.norm(d)) ** 2
                x = min(1.0, (ts.Ts[l] - th) / taper)
                fade = 3 * x**2 - 2 * x**3
                Jv += w * fade * ((v - vp) @ d / (np.linalg.norm(d) + eps)) ** 2
    assert costs.cost_d(c, T, K, ts)[0] == pytest.approx(Jd, rel=1e-12)
    assert costs.cost_v(c, T, K, ts, eps)[0] == pytest.approx(Jv, rel=1e-12)
    assert Jd > 0 and Jv > 0


def test_nospatial_radius_is_zero() -> None:
    ts = _threats(5, spatial=False)
    assert ts.alpha == ts.beta == ts.gamma == 0.0
    assert ts.R_s == ThreatConfig().safety_radius_m
    np.testing.assert_array_equal(ts.radius(np.linspace(0, 2, 5)), 0.0)


def test_smoothed_l1_is_c1_and_matches_definition() -> None:
    mu = 1e-2
    x = np.linspace(-0.02, 0.03, 501)
    f, df = costs.smoothed_l1(x, mu)
    ref = np.where(x <= 0, 0.0, np.where(x < mu, x**3 / mu**2 - x**4 / (2 * mu**3), x - mu / 2))
    np.testing.assert_allclose(f, ref, atol=1e-15)
    h = 1e-7
    num = (costs.smoothed_l1(x + h, mu)[0] - costs.smoothed_l1(x - h, mu)[0]) / (2 * h)
    np.testing.assert_allclose(df, num, atol=1e-6)


def test_signed_distance_gradients() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform([0, -0.5, 0.5], [2, 1, 2], (300, 3))
    for ob in OBSTACLES:
        sd, g = costs.signed_distance(p, ob)
        num = np.stack([(costs.signed_distance(p + e, ob)[0] - costs.signed_distance(p - e, ob)[0])
                        / 2e-6 for e in np.eye(3) * 1e-6], axis=-1)
        np.testing.assert_allclose(g, num, atol=1e-6)
    sd, _ = costs.signed_distance(np.array([[0.0, 0.0, 0.0], [1.3, 0.3, 1.4]]),
                              costs.Box(np.array([-1.0, -1, -1]), np.array([1.0, 1, 1])))
    assert sd[0] == pytest.approx(-1.0) and sd[1] == pytest.approx(np.sqrt(0.3**2 + 0.4**2))


@pytest.mark.parametrize("seed", [12, 14, 17])
def test_full_objective_gradient_in_q_tau(seed: int) -> None:
    """Eq. 6 through MINCO and the time map: dJ/dq, dJ/dτ against central differences."""
    rng = np.random.default_rng(seed)
    cfg = PlanningConfig(samples_per_piece=K, v_max=1.5, a_max=3.0, chi_d=1e3)
    ts = _threats(seed)
    head = np.array([[0, 0, 1.5], [0.3, 0.1, 0], [0, 1, 0]])
    tail = np.array([[0, 0, 1.5], [0, 0, 0], [0, 0, 0]])
    obstacles = [costs.Sphere(np.array([0.1, 0.1, 1.4]), 0.3)]
    obj = UadObjective(head, tail, 5, ts, cfg, obstacles, 1.8, 1.9)
    x = obj.join(np.array([0, 0, 1.5]) + rng.normal(0, 0.4, (4, 3)), rng.uniform(0.2, 0.5, 5))
    f, g = obj(x)
    num = np.array([(obj(x + e)[0] - obj(x - e)[0]) / (2 * H) for e in np.eye(x.size) * H])
    assert _rel(g, num) < TOL
    terms = obj.terms(x)
    assert sum(terms.values()) == pytest.approx(f, rel=1e-12)
    assert all(v > 0 for v in terms.values())  # every term active in these cases
