"""Own L-BFGS with the Lewis–Overton weak-Wolfe line search."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.planning import lbfgs
from dodgelab.planning.lbfgs import LbfgsParams, minimize


def rosenbrock(x: np.ndarray) -> tuple[float, np.ndarray]:
    f = float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))
    g = np.zeros_like(x)
    g[:-1] = -400.0 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2.0 * (1 - x[:-1])
    g[1:] += 200.0 * (x[1:] - x[:-1] ** 2)
    return f, g


def test_rosenbrock_converges() -> None:
    res = minimize(rosenbrock, np.array([-1.2, 1.0, -0.5, 0.8]),
                   LbfgsParams(delta=1e-14, max_iterations=2000))
    np.testing.assert_allclose(res.x, 1.0, atol=1e-5)
    assert res.status in (lbfgs.CONVERGED, lbfgs.LINESEARCH_FAILED)


def test_ill_conditioned_quadratic_against_linear_solve() -> None:
    rng = np.random.default_rng(0)
    Q = rng.normal(size=(12, 12))
    A = Q @ Q.T + np.diag(np.geomspace(1e-2, 1e3, 12))
    b = rng.normal(size=12)
    res = minimize(lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b), np.zeros(12),
                   LbfgsParams(delta=1e-15, g_epsilon=1e-12, max_iterations=5000))
    np.testing.assert_allclose(res.x, np.linalg.solve(A, b), rtol=1e-6, atol=1e-8)


def test_kinked_cost_reaches_the_kink() -> None:
    """f = |x0 - 1| + 10|x1 + 2| + x2² is nonsmooth at the minimiser; weak Wolfe copes."""
    def f(x):
        return (abs(x[0] - 1) + 10 * abs(x[1] + 2) + x[2] ** 2,
                np.array([np.sign(x[0] - 1), 10 * np.sign(x[1] + 2), 2 * x[2]]))
    res = minimize(f, np.array([3.0, 4.0, 1.0]), LbfgsParams(max_iterations=500, delta=1e-12))
    np.testing.assert_allclose(res.x, [1.0, -2.0, 0.0], atol=1e-4)


def test_accepted_steps_satisfy_weak_wolfe() -> None:
    seen: list[tuple[np.ndarray, float, np.ndarray]] = []

    def f(x):
        val, g = rosenbrock(x)
        seen.append((x.copy(), val, g.copy()))
        return val, g

    x0 = np.array([-1.2, 1.0])
    f0, g0 = rosenbrock(x0)
    d = -g0
    p = LbfgsParams()
    ok, x1, f1, g1, step, _ = lbfgs._line_search(f, x0, f0, g0, d, 1.0 / np.linalg.norm(d), p)
    assert ok
    assert f1 <= f0 + p.f_dec_coeff * step * (g0 @ d)
    assert g1 @ d >= p.s_curv_coeff * (g0 @ d)


def test_non_finite_start_and_memory_reuse() -> None:
    res = minimize(lambda x: (float("nan"), x), np.ones(3))
    assert res.status == lbfgs.NOT_FINITE and res.n_evals == 1
    first = minimize(rosenbrock, np.array([-1.2, 1.0]), LbfgsParams(max_iterations=20))
    again = minimize(rosenbrock, first.x, LbfgsParams(delta=1e-14, max_iterations=2000),
                     memory=first.memory)
    np.testing.assert_allclose(again.x, 1.0, atol=1e-5)


def test_max_iterations_is_respected() -> None:
    res = minimize(rosenbrock, np.array([-1.2, 1.0]), LbfgsParams(max_iterations=3, past=0))
    assert res.n_iter == 3 and res.status == lbfgs.MAX_ITERATIONS
    assert res.f < rosenbrock(np.array([-1.2, 1.0]))[0]


@pytest.mark.parametrize("x0", [np.zeros(2), np.array([5.0, -5.0])])
def test_zero_gradient_start_or_far_start(x0: np.ndarray) -> None:
    res = minimize(lambda x: (float(np.sum((x - 1) ** 2)), 2 * (x - 1)), x0,
                   LbfgsParams(delta=1e-14))
    np.testing.assert_allclose(res.x, 1.0, atol=1e-6)


def test_interpolating_line_search_also_satisfies_weak_wolfe_and_converges() -> None:
    p = LbfgsParams(interpolate=True, delta=1e-14, max_iterations=2000)
    x0 = np.array([-1.2, 1.0])
    f0, g0 = rosenbrock(x0)
    ok, x1, f1, g1, step, _ = lbfgs._line_search(rosenbrock, x0, f0, g0, -g0,
                                                 1.0 / np.linalg.norm(g0), p)
    assert ok and f1 <= f0 + p.f_dec_coeff * step * (g0 @ -g0)
    assert g1 @ -g0 >= p.s_curv_coeff * (g0 @ -g0)
    res = minimize(rosenbrock, np.array([-1.2, 1.0, -0.5, 0.8]), p)
    np.testing.assert_allclose(res.x, 1.0, atol=1e-5)
    # the interpolated step stays inside the bracket's safeguard
    for f_hi in (0.0, 10.0, 1e6):
        s = lbfgs._next_in_bracket(0.0, 1.0, 1.0, -1.0, f_hi, True)
        assert 0.1 <= s <= 0.5
