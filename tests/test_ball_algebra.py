"""The baseline's BLAS-free small algebra against numpy/LAPACK (an independent computation)."""

from __future__ import annotations

import numpy as np

from dodgelab.perception.ball import (
    CaKalman,
    ballistic_fit,
    fit_sigma,
    largest_eig_psd,
    rigid_inverse,
)


def test_ballistic_fit_matches_lapack_least_squares() -> None:
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 0.9, 12))
    p = rng.normal(size=(12, 3))
    p0, v0 = ballistic_fit(t, p, 0.95, 9.81)
    s = t - 0.95
    y = p.copy()
    y[:, 2] += 0.5 * 9.81 * s * s
    sol = np.linalg.lstsq(np.stack([np.ones_like(s), s], axis=1), y, rcond=None)[0]
    np.testing.assert_allclose(p0, sol[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v0, sol[1], rtol=1e-12, atol=1e-12)


def test_ballistic_fit_recovers_an_exact_parabola() -> None:
    t = np.linspace(0.0, 0.3, 7)
    p0, v0 = np.array([1.0, -2.0, 1.5]), np.array([-8.0, 0.5, 3.0])
    s = t - 0.3
    p = p0 + v0 * s[:, None] + 0.5 * np.array([0, 0, -9.81]) * (s * s)[:, None]
    q0, w0 = ballistic_fit(t, p, 0.3)
    np.testing.assert_allclose(q0, p0, atol=1e-12)
    np.testing.assert_allclose(w0, v0, atol=1e-10)


def test_fit_sigma_matches_the_normal_equations_inverse() -> None:
    sh = np.array([-0.4, -0.3, -0.2, -0.1, 0.0])
    s = np.array([0.0, 0.2, 1.0, 3.0])
    A = np.stack([np.ones(5), sh], axis=1)
    C = np.linalg.inv(A.T @ A)
    want = 0.07 * np.sqrt(C[0, 0] + 2 * C[0, 1] * s + C[1, 1] * s * s)
    np.testing.assert_allclose(fit_sigma(sh, s, 0.07), want, rtol=1e-12)


def test_largest_eigenvalue_and_rigid_inverse_match_lapack() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        B = rng.normal(size=(3, 3)) * rng.uniform(0.01, 100.0)
        P = B @ B.T
        assert np.isclose(largest_eig_psd(P), np.linalg.eigvalsh(P)[-1], rtol=1e-12)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        T = np.eye(4)
        T[:3, :3] = Q
        T[:3, 3] = rng.normal(size=3)
        np.testing.assert_allclose(rigid_inverse(T), np.linalg.inv(T), atol=1e-12)


def test_kalman_update_matches_the_textbook_formula_in_lapack() -> None:
    kf = CaKalman(np.array([1.0, 2.0, 3.0, 50.0, 1.0]), 1 / 30, 10.0, 1.0, 5000.0, 4e6, 9e6)
    kf.predict()
    P, x = kf.P.copy(), kf.x.copy()
    z = np.array([1.3, 1.9, 3.2, 52.0, 1.1])
    H, R = kf.H, kf.R
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    kf.update(z)
    np.testing.assert_allclose(kf.x, x + K @ (z - H @ x), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(kf.P, (np.eye(13) - K @ H) @ P, rtol=1e-9, atol=1e-6)
