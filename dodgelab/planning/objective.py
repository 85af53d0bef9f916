"""The MINCO objective frame of eq. 6: cost and gradient over x = [q, τ] (§III-B-2).

A planner's objective is a :class:`MincoObjective` subclass that adds its sampled
terms; the compiled UAD kernel (``planning/kernels.py``) is checked against this numpy
code by the tests.
"""

from __future__ import annotations

import numpy as np

from dodgelab.config import PlanningConfig
from dodgelab.planning import costs
from dodgelab.planning.minco import Minco, T_to_tau, dT_dtau, jerk_energy, tau_to_T


class MincoObjective:
    """A MINCO objective over x = [q (M-1)×3 row-major, τ (M)] (eq. 6's frame).

    ``__call__`` assembles ω_s J_s + ω_t ΣT + the sampled integrands + the coverage
    term and propagates the gradient to (q, τ); a subclass adds its own sampled terms
    in :meth:`integrand` (UAD: J_o, J_d, J_v; the baseline: its clearance cost)."""

    M: int
    minco: Minco
    cfg: PlanningConfig
    T_cover: float
    T_max: float
    n_evals: int

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q (M-1, 3), T (M,)) from the optimisation vector."""
        n = 3 * (self.M - 1)
        return x[:n].reshape(self.M - 1, 3), tau_to_T(x[n:])

    def join(self, q: np.ndarray, T: np.ndarray) -> np.ndarray:
        """The optimisation vector for waypoints ``q`` and durations ``T``."""
        return np.concatenate([np.asarray(q, float).ravel(), T_to_tau(T)])

    def integrand(self, smp: costs.Samples, itg: costs.Integrand) -> costs.Integrand:
        """``itg`` (J_f's) plus the subclass's own sampled terms."""
        return itg

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        self.n_evals += 1
        c = self.cfg
        n = 3 * (self.M - 1)
        if not np.all(np.isfinite(x)):
            return float("inf"), np.zeros_like(x)
        q, T = self.split(x)
        m = self.minco
        m.set(q, T)
        E, dc, dT = jerk_energy(m.coeffs, T, m.Tpow)  # J_s
        wf = c.w_f * c.chi_f
        smp = costs.sample(m.coeffs, T, c.samples_per_piece, m.Tpow)
        itg = costs.feasibility_integrand(smp, c.v_max, c.a_max, c.smoothing_mu, wf)  # J_f
        Jp, dcp, dTp = costs.integrate(smp, self.integrand(smp, itg))
        Jc, _, dTc = costs.cost_cover(m.coeffs, T, self.T_cover, self.T_max, c.smoothing_mu)
        Tu = float(np.sum(T))
        J = c.w_s * E + c.w_t * Tu + Jp + wf * Jc  # eq. 6
        dc *= c.w_s
        dc += dcp
        dT *= c.w_s
        dT += dTp + wf * dTc + c.w_t
        dq, dTt = m.propagate(dc, dT)
        g = np.empty_like(x)
        g[:n] = dq.ravel()
        g[n:] = dTt * dT_dtau(x[n:])
        return float(J), g
