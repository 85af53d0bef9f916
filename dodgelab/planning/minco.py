"""MINCO, s = 3: minimum-jerk piecewise quintics (paper eq. 5; GCOPTER, Wang et al. 2022).

Notation follows ``shared/reference/minco.md``: ``M`` pieces with durations ``T``,
interior waypoints ``q`` (the end of piece i is ``q[i]``), coefficients ``c`` stored
(M, 6, 3) in ascending powers of local time. The coefficients solve the banded
system ``A(T) c = b(q, head, tail)`` (6M x 6M, 6 sub- and 6 super-diagonals), solved
once per :meth:`Minco.set` by a banded LU whose factors are reused for the adjoint
solve of :meth:`Minco.propagate` (compiled, :mod:`dodgelab.planning.kernels`).

Nothing here calls BLAS/LAPACK, whose kernels are chosen per CPU and differ in their
last bits: products are ``einsum`` (which does not call BLAS) or written out, powers
are repeated multiplications (``numpy.power`` is vectorised per CPU too).
"""

from __future__ import annotations

import math

import numpy as np

from dodgelab.planning import kernels

FALLING = np.array([[math.perm(k, d) for k in range(6)] for d in range(6)], dtype=float)
"""FALLING[d, k] = k!/(k−d)!: the factor of t^(k−d) in the d-th derivative of t^k."""


def powers(t: np.ndarray, n: int = 6) -> np.ndarray:
    """t^k, k = 0..n-1, by repeated multiplication: shape ``t.shape + (n,)``."""
    t = np.asarray(t, dtype=float)
    out = np.empty(t.shape + (n,))
    out[..., 0] = 1.0
    for k in range(1, n):
        np.multiply(out[..., k - 1], t, out=out[..., k])
    return out


def beta(t: np.ndarray, d: int) -> np.ndarray:
    """β_d(t): the d-th derivative of [1, t, ..., t^5], shape ``t.shape + (6,)``."""
    tp = powers(t)
    out = np.zeros(tp.shape)
    for k in range(d, 6):
        out[..., k] = FALLING[d, k] * tp[..., k - d]
    return out


def tau_to_T(tau: np.ndarray) -> np.ndarray:
    """GCOPTER's C² duration map T(τ) (minco.md §3): ½τ²+τ+1 for τ>0, 1/(½τ²−τ+1) else
    (a compiled loop: a few elements, called per solve)."""
    tau = np.asarray(tau, dtype=float)
    return kernels.tau_to_T(np.ascontiguousarray(tau).reshape(-1)).reshape(tau.shape)


def T_to_tau(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tau_to_T` (T > 0): √(2T − 1) − 1 for T > 1, 1 − √(2/T − 1)
    else (compiled, as :func:`tau_to_T`)."""
    T = np.asarray(T, dtype=float)
    return kernels.T_to_tau(np.ascontiguousarray(T).reshape(-1)).reshape(T.shape)


def dT_dtau(tau: np.ndarray) -> np.ndarray:
    """dT/dτ of :func:`tau_to_T`."""
    tau = np.asarray(tau, dtype=float)
    den = (0.5 * tau - 1.0) * tau + 1.0
    return np.where(tau > 0, tau + 1.0, (1.0 - tau) / (den * den))


def eval_pieces(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """Evaluate the ``order``-th derivative of piecewise quintics at times ``t``.

    ``t`` is measured from the start of the first piece and clamped to [0, ΣT] (the
    trajectory holds its end state). Returns ``t.shape + (3,)`` (compiled loop).
    """
    t = np.asarray(t, dtype=float)
    if not 0 <= order <= 5:
        raise ValueError("derivative order must be 0..5")
    out = kernels.eval_pieces(np.ascontiguousarray(coeffs, dtype=float),
                              np.ascontiguousarray(T, dtype=float).reshape(-1),
                              np.ascontiguousarray(t.reshape(-1)), int(order))
    return out.reshape(t.shape + (3,))


_QPOW = np.array([[a + b - 5 for b in range(3, 6)] for a in range(3, 6)])  # T power of Q_ab
_QCOEF = np.array([[FALLING[3, a] * FALLING[3, b] / (a + b - 5) for b in range(3, 6)]
                   for a in range(3, 6)])


def jerk_energy(c: np.ndarray, T: np.ndarray, Tp: np.ndarray | None = None
                ) -> tuple[float, np.ndarray, np.ndarray]:
    """E = Σ_i tr(c_iᵀ Q(T_i) c_i) = Σ_i ∫₀^{T_i} ‖p_i⁽³⁾‖² dt and its partials
    (∂E/∂c (M, 6, 3), ∂E/∂T (M,)), minco.md §2. ``Tp`` = T[:, None] ** arange(6) if
    already computed."""
    if Tp is None:
        Tp = powers(T)
    Q = _QCOEF * Tp[:, _QPOW]  # (M, 3, 3), Q_ab = a!b!/((a-3)!(b-3)!) T^{a+b-5}/(a+b-5)
    C = c[:, 3:]
    QC = np.einsum("mab,mbx->max", Q, C)
    dc = np.zeros_like(c)
    np.multiply(QC, 2.0, out=dc[:, 3:])
    jT = np.einsum("ma,max->mx", FALLING[3, 3:] * Tp[:, :3], C)  # p⁽³⁾(T_i) = ∂E_i/∂T_i
    return float(np.einsum("max,max->", C, QC)), dc, np.einsum("mx,mx->m", jT, jT)


class Minco:
    """Minimum-jerk trajectory class with fixed head and tail states (paper eq. 5).

    ``head`` and ``tail`` are (3, 3) arrays whose rows are position, velocity and
    acceleration. Call :meth:`set` with interior waypoints ``q`` (M-1, 3) and
    durations ``T`` (M,) before reading :attr:`coeffs` or calling the other methods.
    """

    def __init__(self, head: np.ndarray, tail: np.ndarray) -> None:
        self.head = np.array(head, dtype=float).reshape(3, 3)
        self.tail = np.array(tail, dtype=float).reshape(3, 3)
        self._M = 0
        self._c: np.ndarray | None = None
        self.T = np.zeros(0)
        self.Tpow = np.zeros((0, 6))

    # --- public API -------------------------------------------------------------
    def set(self, q: np.ndarray, T: np.ndarray) -> None:
        """Solve A(T) c = b(q, head, tail) for the coefficients (banded LU, O(M))."""
        T = np.array(T, dtype=float).reshape(-1)
        M = T.shape[0]
        if M < 1:
            raise ValueError("MINCO needs at least one piece")
        q = np.ascontiguousarray(q, dtype=float).reshape(M - 1, 3)
        c, Tpow, lu, piv, ok = kernels.minco_set(self.head, self.tail, q, T)
        if not ok:
            raise ValueError("MINCO system singular; durations must be > 0")
        self._lu, self._piv = lu, piv
        self._c = c
        self._M = M
        self.T = T
        self.Tpow = Tpow  # T_i^k, k = 0..5: reused by the costs and the adjoint
        self.q = q

    @property
    def coeffs(self) -> np.ndarray:
        """(M, 6, 3) coefficients, ascending powers of local time."""
        if self._c is None:
            raise RuntimeError("call Minco.set(q, T) first")
        return self._c

    @property
    def pieces(self) -> int:
        """Number of pieces M."""
        return self._M

    def energy(self) -> float:
        """Jerk energy ∫‖p⁽³⁾‖² dt (minco.md §2)."""
        return jerk_energy(self.coeffs, self.T)[0]

    def energy_partials(self) -> tuple[np.ndarray, np.ndarray]:
        """(∂E/∂c (M, 6, 3), ∂E/∂T (M,)) with the other argument held fixed."""
        _, dc, dT = jerk_energy(self.coeffs, self.T, self.Tpow)
        return dc, dT

    def energy_grad(self) -> tuple[np.ndarray, np.ndarray]:
        """Total (dE/dq (M-1, 3), dE/dT (M,)) through the linear map c = M(q, T)."""
        return self.propagate(*self.energy_partials())

    def propagate(self, dF_dc: np.ndarray, dF_dT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map a cost's partials (∂F/∂c, ∂F/∂T) to total (dF/dq, dF/dT) (minco.md §2).

        One adjoint solve G = A⁻ᵀ ∂F/∂c with the stored LU factors, then
        dF/dq_i = G[6i+5] and dF/dT_i = ∂F/∂T_i − ⟨G, (∂A/∂T_i) c⟩.
        """
        M = self._M
        dc = np.ascontiguousarray(dF_dc, dtype=float).reshape(M, 6, 3)
        dT = np.ascontiguousarray(dF_dT, dtype=float).reshape(M)
        return kernels.minco_propagate(self._lu, self._piv, self.coeffs, self.Tpow, dc, dT)

    def evaluate(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """Derivative ``order`` (0 position, 1 velocity, ...) at global times ``t`` ≥ 0."""
        return eval_pieces(self.coeffs, self.T, t, order)
