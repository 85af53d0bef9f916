"""MINCO, s = 3: minimum-jerk piecewise quintics (paper eq. 5; GCOPTER, Wang et al. 2022).

Notation follows ``shared/reference/minco.md``: ``M`` pieces with durations ``T``,
interior waypoints ``q`` (the end of piece i is ``q[i]``), coefficients ``c`` stored
(M, 6, 3) in ascending powers of local time. The coefficients solve the banded
system ``A(T) c = b(q, head, tail)`` (6M x 6M, 6 sub- and 6 super-diagonals), solved
once per :meth:`Minco.set` by a banded LU whose factors are reused for the adjoint
solve of :meth:`Minco.propagate`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

_KL = 6  # lower bandwidth of A(T)
_KU = 6  # upper bandwidth of A(T)
FALLING = np.array([[math.perm(k, d) for k in range(6)] for d in range(6)], dtype=float)
"""FALLING[d, k] = k!/(k−d)!: the factor of t^(k−d) in the d-th derivative of t^k."""


def beta(t: np.ndarray, d: int) -> np.ndarray:
    """β_d(t): the d-th derivative of [1, t, ..., t^5], shape ``t.shape + (6,)``."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (6,))
    for k in range(d, 6):
        out[..., k] = FALLING[d, k] * t ** (k - d)
    return out


def tau_to_T(tau: np.ndarray) -> np.ndarray:
    """GCOPTER's C² duration map T(τ) (minco.md §3): ½τ²+τ+1 for τ>0, 1/(½τ²−τ+1) else."""
    tau = np.asarray(tau, dtype=float)
    return np.where(tau > 0, (0.5 * tau + 1.0) * tau + 1.0, 1.0 / ((0.5 * tau - 1.0) * tau + 1.0))


def T_to_tau(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tau_to_T` (T > 0)."""
    T = np.asarray(T, dtype=float)
    hi = np.sqrt(np.maximum(2.0 * T - 1.0, 0.0)) - 1.0
    lo = 1.0 - np.sqrt(np.maximum(2.0 / np.maximum(T, 1e-300) - 1.0, 0.0))
    return np.where(T > 1.0, hi, lo)


def dT_dtau(tau: np.ndarray) -> np.ndarray:
    """dT/dτ of :func:`tau_to_T`."""
    tau = np.asarray(tau, dtype=float)
    den = (0.5 * tau - 1.0) * tau + 1.0
    return np.where(tau > 0, tau + 1.0, (1.0 - tau) / (den * den))


def eval_pieces(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """Evaluate the ``order``-th derivative of piecewise quintics at times ``t``.

    ``t`` is measured from the start of the first piece and clamped to [0, ΣT] (the
    trajectory holds its end state). Returns ``t.shape + (3,)``.
    """
    t = np.asarray(t, dtype=float)
    ends = np.cumsum(T)
    tc = np.clip(t, 0.0, ends[-1])
    idx = np.minimum(np.searchsorted(ends, tc, side="right"), len(T) - 1)
    local = tc - (ends[idx] - T[idx])
    return np.einsum("...k,...kx->...x", beta(local, order), coeffs[idx])


_QPOW = np.array([[a + b - 5 for b in range(3, 6)] for a in range(3, 6)])  # T power of Q_ab
_QCOEF = np.array([[FALLING[3, a] * FALLING[3, b] / (a + b - 5) for b in range(3, 6)]
                   for a in range(3, 6)])
_JROWS = np.array([3, 4, 0, 0, 1, 2])  # derivative order − 1 met by each junction row
_ENDIDX = np.array([[max(k - d, 0) for k in range(6)] for d in range(1, 6)])  # T power of β_d


def jerk_energy(c: np.ndarray, T: np.ndarray, Tp: np.ndarray | None = None
                ) -> tuple[float, np.ndarray, np.ndarray]:
    """E = Σ_i tr(c_iᵀ Q(T_i) c_i) = Σ_i ∫₀^{T_i} ‖p_i⁽³⁾‖² dt and its partials
    (∂E/∂c (M, 6, 3), ∂E/∂T (M,)), minco.md §2. ``Tp`` = T[:, None] ** arange(6) if
    already computed."""
    if Tp is None:
        Tp = T[:, None] ** np.arange(6)
    Q = _QCOEF * Tp[:, _QPOW]  # (M, 3, 3), Q_ab = a!b!/((a-3)!(b-3)!) T^{a+b-5}/(a+b-5)
    C = c[:, 3:]
    QC = Q @ C
    dc = np.zeros_like(c)
    np.multiply(QC, 2.0, out=dc[:, 3:])
    jT = (FALLING[3, 3:] * Tp[:, :3])[:, None, :] @ C  # p⁽³⁾(T_i): ∂E_i/∂T_i = ‖p⁽³⁾(T_i)‖²
    return float(np.vdot(C, QC)), dc, np.einsum("mix,mix->m", jT, jT)


def _pattern(M: int) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray,
                              np.ndarray, np.ndarray]:
    """The constant band of A(T) and where (and how) the T-dependent entries go."""
    n = 6 * M
    const_r, const_c, const_v = [0, 1, 2], [0, 1, 2], [1.0, 1.0, 2.0]
    var_r, var_c, var_piece, var_pow, var_coef = [], [], [], [], []
    for i in range(M):
        if i < M - 1:
            r = 6 * i + 3
            # rows r..r+5: jerk, snap, waypoint, p, v, a (minco.md §1 table)
            orders = ((r, 3), (r + 1, 4), (r + 2, 0), (r + 3, 0), (r + 4, 1), (r + 5, 2))
            nxt = ((r, 6 * (i + 1) + 3, -6.0), (r + 1, 6 * (i + 1) + 4, -24.0),
                   (r + 3, 6 * (i + 1), -1.0), (r + 4, 6 * (i + 1) + 1, -1.0),
                   (r + 5, 6 * (i + 1) + 2, -2.0))
            for rr, cc, vv in nxt:
                const_r.append(rr)
                const_c.append(cc)
                const_v.append(vv)
        else:
            orders = ((n - 3, 0), (n - 2, 1), (n - 1, 2))
        for rr, d in orders:
            for k in range(d, 6):
                var_r.append(rr)
                var_c.append(6 * i + k)
                var_piece.append(i)
                var_pow.append(k - d)
                var_coef.append(FALLING[d, k])
    band_row = _KL + _KU  # LAPACK gbtrf storage: ab[kl+ku+i-j, j]
    ab0 = np.zeros((2 * _KL + _KU + 1, n))
    cr, cc = np.array(const_r), np.array(const_c)
    ab0[band_row + cr - cc, cc] = const_v
    vr, vc = np.array(var_r), np.array(var_c)
    return (ab0, (band_row + vr - vc, vc), np.array(var_piece), np.array(var_pow),
            np.array(var_coef))


_PATTERNS: dict[int, tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray,
                           np.ndarray, np.ndarray]] = {}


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

    # --- structure of A(T), cached per number of pieces -------------------------
    def _build_pattern(self, M: int) -> None:
        cached = _PATTERNS.get(M)
        if cached is None:
            cached = _PATTERNS[M] = _pattern(M)
        self._ab0, self._var_idx, self._var_piece, self._var_pow, self._var_coef = cached
        self._M = M

    # --- public API -------------------------------------------------------------
    def set(self, q: np.ndarray, T: np.ndarray) -> None:
        """Solve A(T) c = b(q, head, tail) for the coefficients (banded LU, O(M))."""
        T = np.array(T, dtype=float).reshape(-1)
        M = T.shape[0]
        if M < 1:
            raise ValueError("MINCO needs at least one piece")
        q = np.asarray(q, dtype=float).reshape(M - 1, 3)
        if M != self._M:
            self._build_pattern(M)
        Tpow = T[:, None] ** np.arange(6)
        ab = self._ab0.copy()
        ab[self._var_idx] = self._var_coef * Tpow[self._var_piece, self._var_pow]
        lu, piv, info = lapack.dgbtrf(ab, _KL, _KU)
        if info != 0:
            raise ValueError(f"MINCO system singular (info={info}); durations must be > 0")
        b = np.zeros((6 * M, 3))
        b[0:3] = self.head
        b[5:6 * M - 3:6] = q
        b[6 * M - 3:] = self.tail
        c, info = lapack.dgbtrs(lu, _KL, _KU, b, piv)
        self._lu, self._piv = lu, piv
        self._c = c.reshape(M, 6, 3)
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
        c, M = self.coeffs, self._M
        rhs = np.asarray(dF_dc, dtype=float).reshape(6 * M, 3)
        G, _ = lapack.dgbtrs(self._lu, _KL, _KU, rhs, self._piv, trans=1)
        dT = np.array(dF_dT, dtype=float).reshape(M)
        # derivatives of order 1..5 of every piece at its end, (M, 5, 3)
        D = (FALLING[1:] * self.Tpow[:, _ENDIDX]) @ c
        if M > 1:
            # junction rows r..r+5 meet p⁽⁴⁾, p⁽⁵⁾, ṗ, ṗ, p̈, p⁽³⁾ of piece i at T_i
            Gs = G[3:6 * M - 3].reshape(M - 1, 6, 3)
            dT[:-1] -= np.einsum("mrx,mrx->m", Gs, D[:-1, _JROWS])
        dT[-1] -= np.vdot(G[6 * M - 3:], D[-1, :3])
        dq = G[5:6 * M - 3:6].copy()
        return dq, dT

    def evaluate(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """Derivative ``order`` (0 position, 1 velocity, ...) at global times ``t`` ≥ 0."""
        return eval_pieces(self.coeffs, self.T, t, order)
