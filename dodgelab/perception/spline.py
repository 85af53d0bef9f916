"""Cubic smoothing spline over a PAPT window (§III-A-2: per-axis cubic spline regression).

Smoothing rule. Each axis is fitted with FITPACK's smoothing criterion (the one behind
``scipy.interpolate.UnivariateSpline`` / ``make_splrep``) on the fixed knot set of the
interpolating cubic (interior knots at t_2..t_{n-3}): among cubic splines whose residual
``sum (f(t_i) - y_i)^2 <= S`` it takes the one with the smallest sum of squared jumps of
f''' at the knots, with ``S = spline_smoothing * n * spline_sigma_m^2`` (Reinsch's rule:
residual at the expected noise level). A window that a single cubic already fits to S
gives that cubic. Unlike the natural ∫f''² spline it does not force a = 0 at the newest
frame, which is where a throw's acceleration first shows. Solved in closed form per
window (truncated-power basis, one 6x6 SVD, a scalar Newton solve for the multiplier);
``tests/test_papt.py`` checks it against ``scipy.interpolate.make_splrep``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dodgelab.detlinalg import inv, matmul, svd

SPLINE_PENALTIES = ("jumps", "jerk")


@dataclass
class SmoothingSpline:
    """Cubic smoothing spline of (t_i, y_i), several columns at once (see module doc).

    ``f(t) = sum_k beta_k tau^k + sum_j b_j (tau - kappa_j)_+^3`` with ``tau = (t - t0)/T``
    and knots ``kappa = tau_2..tau_{n-3}``: the jump of the third derivative at knot j is
    6 b_j / T^3, so the criterion is a ridge on b. The n x n basis matrix X at the data is
    invertible, so with ``W = (X^-1)[4:]`` the fit is ``min |y - f|^2 + lambda |W f|^2``;
    in the SVD of W the residual is ``sum_j c_j^2 / (1 + rho / sigma_j^2)^2`` with
    ``c = V^T y`` and ``rho = 1/lambda``, solved for ``RSS = s`` per column.
    """

    t0: float
    T: float
    kappa: np.ndarray  # (n-4,) interior knots in tau
    theta: np.ndarray  # (n, m) coefficients [beta (4); b (n-4)]
    rss: np.ndarray  # (m,) residual sum of squares reached

    @classmethod
    def fit(cls, t: np.ndarray, y: np.ndarray, s: float, penalty: str = "jumps"
            ) -> SmoothingSpline:
        """Fit ``y`` (n,) or (n, m) at increasing ``t`` (n >= 4) with residual bound ``s``.

        ``penalty``: ``"jumps"`` minimises the squared jumps of the third derivative at the
        knots (FITPACK; the smoothest fit is the least-squares cubic); ``"jerk"`` minimises
        the integral of the squared third derivative over the window (the smoothest fit is
        the least-squares quadratic, whose end-point velocity is 2-3x less noisy).
        """
        if penalty not in SPLINE_PENALTIES:
            raise ValueError(f"penalty must be one of {SPLINE_PENALTIES}, not {penalty!r}")
        t = np.asarray(t, float)
        y2 = np.asarray(y, float).reshape(len(t), -1)
        n = t.shape[0]
        if n < 4:
            raise ValueError("a cubic smoothing spline needs at least 4 points")
        t0, T = float(t[0]), float(t[-1] - t[0])
        if not T > 0:
            raise ValueError("stamps must be increasing")
        tau = (t - t0) / T
        kappa = tau[2:-2]
        Xinv = inv(_basis(tau, kappa, 0))  # BLAS-free (dodgelab.detlinalg): same bits on any CPU
        if penalty == "jumps":
            if n == 4:
                return cls(t0, T, kappa, matmul(Xinv, y2), np.zeros(y2.shape[1]))
            W = Xinv[4:]
        else:
            # the third derivative on piece k is 6 (beta_3 + sum_{j<k} b_j) (tau units):
            # sqrt(h_k) times that per piece makes |C theta|^2 its integral (up to 36)
            h = np.diff(np.r_[0.0, kappa, 1.0])
            C = np.zeros((len(h), n))
            C[:, 3] = 1.0
            C[:, 4:] = np.tril(np.ones((len(h), n - 4)), -1)
            W = matmul(np.sqrt(h)[:, None] * C, Xinv)
        _, sig, Vt = svd(W)
        c = matmul(Vt, y2)  # (n-4, m)
        s2 = 1.0 / (sig * sig)
        rho = _solve_rho(s2, c * c, s)
        with np.errstate(invalid="ignore"):
            shrink = 1.0 / (1.0 + rho[None, :] * s2[:, None])  # residual factor per component
        shrink = np.where(np.isinf(rho)[None, :], 0.0, shrink)
        r = shrink * c
        f = y2 - matmul(Vt.T, r)
        return cls(t0, T, kappa, matmul(Xinv, f), (r * r).sum(axis=0))

    def __call__(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """The ``nu``-th derivative (0..3) at ``t``: shape (len(t), m)."""
        tau = (np.atleast_1d(np.asarray(t, float)) - self.t0) / self.T
        return matmul(_basis(tau, self.kappa, nu), self.theta) / self.T**nu

    def kinematics(self, t: np.ndarray) -> np.ndarray:
        """Value, first and second derivative at ``t`` (G,) in one go: shape (3, G, m)."""
        tau = (np.asarray(t, float) - self.t0) / self.T
        z = np.maximum(tau[:, None] - self.kappa[None, :], 0.0)
        B = np.zeros((3, tau.shape[0], 4 + self.kappa.shape[0]))
        B[0, :, 0] = B[1, :, 1] = 1.0
        B[0, :, 1] = tau
        B[0, :, 2] = tau * tau
        B[0, :, 3] = tau * tau * tau
        B[1, :, 2] = 2.0 * tau
        B[1, :, 3] = 3.0 * tau * tau
        B[2, :, 2] = 2.0
        B[2, :, 3] = 6.0 * tau
        B[0, :, 4:] = z * z * z
        B[1, :, 4:] = 3.0 * z * z
        B[2, :, 4:] = 6.0 * z
        out = matmul(B, self.theta)
        out[1] /= self.T
        out[2] /= self.T * self.T
        return out


def _basis(tau: np.ndarray, kappa: np.ndarray, nu: int) -> np.ndarray:
    """Truncated-power cubic basis [1, tau, tau^2, tau^3, (tau-kappa)_+^3], nu-th derivative."""
    z = np.maximum(tau[:, None] - kappa[None, :], 0.0)
    o, zr = np.ones_like(tau), np.zeros_like(tau)
    if nu == 0:
        poly = [o, tau, tau * tau, tau * tau * tau]
        trunc = z * z * z
    elif nu == 1:
        poly = [zr, o, 2 * tau, 3 * tau * tau]
        trunc = 3 * z * z
    elif nu == 2:
        poly = [zr, zr, 2 * o, 6 * tau]
        trunc = 6 * z
    elif nu == 3:
        poly = [zr, zr, zr, 6 * o]
        trunc = 6.0 * (z > 0)
    else:
        raise ValueError("derivative order must be 0..3")
    return np.column_stack(poly + [trunc])


def _solve_rho(s2: np.ndarray, c2: np.ndarray, S: float, iters: int = 30) -> np.ndarray:
    """rho (per column) with RSS(rho) = sum_j c2_j / (1 + rho s2_j)^2 = S.

    Reinsch's iteration: Newton on RSS^(-1/2) = S^(-1/2) from rho = 0, which converges
    monotonically (RSS^(-1/2) is concave increasing in rho). rho = 0 is the least-squares
    cubic (kept when it already meets S); S <= 0 gives rho = inf (interpolation). Plain
    floats: for the n - 4 ~ 6 terms of a PAPT window this beats numpy's per-call overhead.
    """
    m = c2.shape[1]
    if S <= 0:
        return np.full(m, np.inf)
    s2l = s2.tolist()
    out = []
    for col in c2.T.tolist():
        rho = 0.0
        for _ in range(iters):
            rss = d = 0.0
            for a, c in zip(s2l, col, strict=True):
                q = 1.0 / (1.0 + rho * a)
                q2 = q * q
                rss += c * q2
                d += c * a * q2 * q  # -dRSS/drho / 2
            if rss <= S * (1.0 + 1e-10) or d <= 0.0:
                break
            rho += rss * (math.sqrt(rss / S) - 1.0) / d
        out.append(rho)
    return np.asarray(out)
