"""MINCO (s = 3): reference vectors, an independent KKT/QP solve, gradients, time map."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve

from dodgelab.planning.minco import Minco, T_to_tau, dT_dtau, tau_to_T

#: a copy of ``shared/reference/minco-vectors.json`` (so a clean clone runs the check)
VECTORS = Path(__file__).resolve().parent / "data" / "minco-vectors.json"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "reference" / "minco-vectors.json"


def rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture(scope="module")
def vectors() -> dict:
    data = json.loads(VECTORS.read_text())
    if SHARED.is_file():  # the copy is the shared reference, unchanged
        assert json.loads(SHARED.read_text()) == data
    return data["cases"]


@pytest.mark.parametrize("case", ["A", "B"])
def test_reference_vectors(vectors: dict, case: str) -> None:
    c = vectors[case]
    m = Minco(np.array(c["head"]), np.array(c["tail"]))
    m.set(np.array(c["q"]), np.array(c["T"]))
    assert rel(m.coeffs, c["coeffs"]) < 1e-9
    assert m.energy() == pytest.approx(c["energy"], rel=1e-9)
    dq, dT = m.energy_grad()
    assert rel(dT, c["dE_dT"]) < 1e-9
    if case == "A":  # dE/dq is 0 up to round-off: compare against the energy scale
        assert np.max(np.abs(dq)) < 1e-9 * c["energy"]
    else:
        assert rel(dq, c["dE_dq"]) < 1e-9


def _jerk_gram(T: float) -> np.ndarray:
    """∫₀^T β₃(t) β₃(t)ᵀ dt by Gauss–Legendre quadrature (exact for degree ≤ 9)."""
    x, w = np.polynomial.legendre.leggauss(8)
    t = 0.5 * T * (x + 1.0)
    B = np.zeros((t.size, 6))
    for k in range(3, 6):
        B[:, k] = math.perm(k, 3) * t ** (k - 3)
    return (B * (0.5 * T * w)[:, None]).T @ B


def _basis(t: float, d: int) -> np.ndarray:
    return np.array([math.perm(k, d) * t ** (k - d) if k >= d else 0.0 for k in range(6)])


def qp_minimum_jerk(head, tail, q, T) -> np.ndarray:
    """Minimise Σ∫‖jerk‖² subject to boundary states, waypoints and C⁰–C² continuity."""
    M = len(T)
    n = 6 * M
    H = np.zeros((n, n))
    for i in range(M):
        H[6 * i:6 * i + 6, 6 * i:6 * i + 6] = _jerk_gram(T[i])
    rows, rhs = [], []
    for d in range(3):
        r = np.zeros(n)
        r[:6] = _basis(0.0, d)
        rows.append(r)
        rhs.append(head[d])
    for i in range(M - 1):
        r = np.zeros(n)
        r[6 * i:6 * i + 6] = _basis(T[i], 0)
        rows.append(r)
        rhs.append(q[i])
        for d in range(3):
            r = np.zeros(n)
            r[6 * i:6 * i + 6] = _basis(T[i], d)
            r[6 * i + 6:6 * i + 12] = -_basis(0.0, d)
            rows.append(r)
            rhs.append(np.zeros(3))
    for d in range(3):
        r = np.zeros(n)
        r[6 * (M - 1):] = _basis(T[-1], d)
        rows.append(r)
        rhs.append(tail[d])
    A, b = np.array(rows), np.array(rhs)
    K = np.block([[2.0 * H, A.T], [A, np.zeros((len(A), len(A)))]])
    sol = solve(K, np.vstack([np.zeros((n, 3)), b]))
    return sol[:n].reshape(M, 6, 3)


@pytest.mark.parametrize("M", list(range(1, 9)))
def test_matches_independent_qp(M: int) -> None:
    rng = np.random.default_rng(100 + M)
    for _ in range(3):
        head = rng.normal(size=(3, 3))
        tail = rng.normal(size=(3, 3))
        q = rng.normal(scale=2.0, size=(M - 1, 3))
        T = rng.uniform(0.3, 2.0, M)
        m = Minco(head, tail)
        m.set(q, T)
        assert rel(m.coeffs, qp_minimum_jerk(head, tail, q, T)) < 1e-9
        # the QP only imposed C²: MINCO's optimality makes jerk and snap continuous too
        ends = np.cumsum(T)[:-1]
        for d in (3, 4):
            jump = m.evaluate(ends - 1e-12, d) - m.evaluate(ends + 1e-12, d)
            assert np.max(np.abs(jump), initial=0.0) < 1e-6 * max(1.0, np.max(np.abs(m.coeffs)))
        np.testing.assert_allclose(m.evaluate(np.array([0.0]), 0)[0], head[0], atol=1e-12)
        np.testing.assert_allclose(m.evaluate(np.array([T.sum()]), 1)[0], tail[1],
                                   rtol=1e-9, atol=1e-9)


def _fd(f, x: np.ndarray, h: float) -> np.ndarray:
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        g[idx] = (f(x + e) - f(x - e)) / (2.0 * h)
    return g


@pytest.mark.parametrize("M", [1, 2, 5])
def test_energy_and_propagate_gradients(M: int) -> None:
    rng = np.random.default_rng(7 + M)
    head, tail = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    q0, T0 = rng.normal(size=(M - 1, 3)), rng.uniform(0.5, 1.5, M)
    W, w = rng.normal(size=(M, 6, 3)), rng.normal(size=M)  # F = <W, c> + <w, T>
    m = Minco(head, tail)

    def E(q, T):
        m.set(q, T)
        return m.energy()

    def F(q, T):
        m.set(q, T)
        return float(np.sum(W * m.coeffs) + w @ T)

    m.set(q0, T0)
    dEq, dET = m.energy_grad()
    dFq, dFT = m.propagate(W, w)
    for fun, gq, gT in ((E, dEq, dET), (F, dFq, dFT)):
        nT = _fd(lambda T, fun=fun: fun(q0, T), T0, 1e-6)
        assert rel(gT, nT) < 1e-6
        if M > 1:
            nq = _fd(lambda q, fun=fun: fun(q, T0), q0, 1e-6)
            assert rel(gq, nq) < 1e-6


def test_time_map_round_trip_and_derivative() -> None:
    tau = np.linspace(-6.0, 6.0, 241)
    T = tau_to_T(tau)
    assert np.all(T > 0) and np.all(np.diff(T) > 0)
    np.testing.assert_allclose(T_to_tau(T), tau, rtol=1e-10, atol=1e-10)
    Ts = np.geomspace(1e-3, 50.0, 200)
    np.testing.assert_allclose(tau_to_T(T_to_tau(Ts)), Ts, rtol=1e-12)
    h = 1e-6
    np.testing.assert_allclose(dT_dtau(tau), (tau_to_T(tau + h) - tau_to_T(tau - h)) / (2 * h),
                               rtol=1e-7, atol=1e-9)
    # C² at the pivot: T = T' = T'' = 1
    assert tau_to_T(np.array(0.0)) == 1.0 and dT_dtau(np.array(0.0)) == 1.0
    d2 = (dT_dtau(np.array(h)) - dT_dtau(np.array(-h))) / (2 * h)
    assert d2 == pytest.approx(1.0, rel=1e-5)


def test_compiled_time_maps_equal_numpy_elementwise_bit_for_bit() -> None:
    """T(τ) and its inverse are compiled loops; numpy's elementwise formulas (what they
    replaced) give the same bits, edge values and NaN included, for any input shape."""
    rng = np.random.default_rng(11)
    tau = np.concatenate([rng.normal(0.0, 2.0, 500), [0.0, -0.0, 1e-300, -1e-300, 40.0,
                                                        -40.0, 1e200, -1e200, np.nan]])
    T = np.concatenate([rng.uniform(0.0, 5.0, 500), np.geomspace(1e-6, 1e6, 50),
                        [1.0, 0.5, 0.0, -0.0, 1e-310, -1.0, np.inf, np.nan]])
    with np.errstate(over="ignore", invalid="ignore"):
        want_T = np.where(tau > 0, (0.5 * tau + 1.0) * tau + 1.0,
                          1.0 / ((0.5 * tau - 1.0) * tau + 1.0))
        hi = np.sqrt(np.maximum(2.0 * T - 1.0, 0.0)) - 1.0
        lo = 1.0 - np.sqrt(np.maximum(2.0 / np.maximum(T, 1e-300) - 1.0, 0.0))
    assert tau_to_T(tau).tobytes() == want_T.tobytes()
    assert T_to_tau(T).tobytes() == np.where(T > 1.0, hi, lo).tobytes()
    assert T_to_tau(T.reshape(-1, 2)).shape == (T.size // 2, 2)
    assert tau_to_T(np.array(0.5)).shape == ()


def test_evaluate_clamps_and_rest_to_rest_closed_form() -> None:
    D, Tt = 2.0, 1.7
    head = np.zeros((3, 3))
    tail = np.zeros((3, 3))
    tail[0, 0] = D
    m = Minco(head, tail)
    m.set(np.zeros((0, 3)), np.array([Tt]))
    assert m.energy() == pytest.approx(720.0 * D**2 / Tt**5, rel=1e-12)
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(m.evaluate(s * Tt)[:, 0], D * (10 * s**3 - 15 * s**4 + 6 * s**5),
                               atol=1e-12)
    np.testing.assert_allclose(m.evaluate(np.array([-1.0, Tt + 5.0]))[:, 0], [0.0, D], atol=1e-12)
