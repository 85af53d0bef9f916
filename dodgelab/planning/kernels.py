"""Compiled MINCO and UAD objective (numba, no fast-math): one call per evaluation.

The numpy code of :mod:`dodgelab.planning.minco` and :mod:`dodgelab.planning.costs`
is the reference; these loops compute the same quantities in a fixed order, without
BLAS/LAPACK, so that

- one evaluation of eq. 6 with its gradient costs tens of µs instead of the ~0.6 ms of
  numpy's per-call dispatch (the arithmetic is a few thousand flops), and
- the result is the same to the last bit on every x86-64 CPU: numba is used without
  fast-math (LLVM may neither reassociate nor contract a·b + c into an FMA), and no
  vendor kernel that is picked per CPU is called.

MINCO (minco.md §1–2): the 6M x 6M banded system A(T) c = b is built densely and
factored by Gaussian elimination with partial pivoting restricted to the band (the
algorithm of LAPACK's ``dgbtf2``: row interchanges, multipliers by the reciprocal
pivot, upper bandwidth kl + ku after pivoting); the adjoint solve of the gradient
reuses the factors.

Speed comes from doing the same operations with less overhead (loops the vectoriser can
take without reassociating, independent chains side by side, work done once that was
done per coordinate or per distance), never from other arithmetic: every sum keeps its
order, and ``tests/test_compiled_bits.py`` pins the results to the bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# the compiled inner product and two-loop recursion of the reference L-BFGS
from dodgelab.planning.lbfgs import _dot, _two_loop

KL = 6  # lower bandwidth of A(T)
KU = 6  # upper bandwidth of A(T)

_jit = njit(cache=True, error_model="numpy", nogil=True)

# FALLING[d, k] = k!/(k−d)! (the same table as minco.FALLING, as a compile-time constant)
_FALL = np.array([[float(math.perm(k, d)) for k in range(6)] for d in range(6)])


@_jit
def tau_to_T(tau: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """GCOPTER's C² duration map T(τ) elementwise (minco.md §3; :func:`minco.tau_to_T`)."""
    out = np.empty(tau.shape[0])
    for i in range(tau.shape[0]):
        t = tau[i]
        if t > 0:
            out[i] = (0.5 * t + 1.0) * t + 1.0
        else:
            out[i] = 1.0 / ((0.5 * t - 1.0) * t + 1.0)
    return out


@_jit
def T_to_tau(T: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Inverse of :func:`tau_to_T` elementwise (:func:`minco.T_to_tau`); ``max`` here
    keeps a NaN first argument, as ``numpy.maximum`` does."""
    out = np.empty(T.shape[0])
    for i in range(T.shape[0]):
        t = T[i]
        if t > 1.0:
            out[i] = math.sqrt(max(2.0 * t - 1.0, 0.0)) - 1.0
        else:
            out[i] = 1.0 - math.sqrt(max(2.0 / max(t, 1e-300) - 1.0, 0.0))
    return out


@_jit
def tpow(T: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """T_i^k, k = 0..5, by repeated multiplication (M, 6)."""
    M = T.shape[0]
    out = np.empty((M, 6))
    for i in range(M):
        out[i, 0] = 1.0
        for k in range(1, 6):
            out[i, k] = out[i, k - 1] * T[i]
    return out


@_jit
def build_A(Tp: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Dense A(T) (6M x 6M) of minco.md §1 from the powers ``Tp`` (M, 6)."""
    M = Tp.shape[0]
    n = 6 * M
    A = np.zeros((n, n))
    A[0, 0] = 1.0
    A[1, 1] = 1.0
    A[2, 2] = 2.0
    for i in range(M):
        if i < M - 1:
            r = 6 * i + 3
            nx = 6 * (i + 1)
            A[r, nx + 3] = -6.0
            A[r + 1, nx + 4] = -24.0
            A[r + 3, nx] = -1.0
            A[r + 4, nx + 1] = -1.0
            A[r + 5, nx + 2] = -2.0
            for row, d in ((r, 3), (r + 1, 4), (r + 2, 0), (r + 3, 0), (r + 4, 1),
                           (r + 5, 2)):
                for k in range(d, 6):
                    A[row, 6 * i + k] = _FALL[d, k] * Tp[i, k - d]
        else:
            for row, d in ((n - 3, 0), (n - 2, 1), (n - 1, 2)):
                for k in range(d, 6):
                    A[row, 6 * i + k] = _FALL[d, k] * Tp[i, k - d]
    return A


@_jit
def band_lu(A: np.ndarray) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    """In-place LU with partial pivoting inside the band (``dgbtf2``): U in the upper
    triangle (bandwidth KL + KU), multipliers below the diagonal (not interchanged),
    ``piv[j]`` the row swapped with j. Returns (piv, ok); ok is False on a zero pivot."""
    n = A.shape[0]
    piv = np.empty(n, dtype=np.int64)
    ok = True
    for j in range(n):
        last = min(n - 1, j + KL)
        p = j
        best = abs(A[j, j])
        for i in range(j + 1, last + 1):
            if abs(A[i, j]) > best:
                best = abs(A[i, j])
                p = i
        piv[j] = p
        if best == 0.0:
            ok = False
            continue
        ju = min(n - 1, j + KL + KU)
        if p != j:
            for k in range(j, ju + 1):
                tmp = A[j, k]
                A[j, k] = A[p, k]
                A[p, k] = tmp
        rp = 1.0 / A[j, j]
        for i in range(j + 1, last + 1):
            A[i, j] *= rp
        for i in range(j + 1, last + 1):
            l = A[i, j]
            if l != 0.0:
                for k in range(j + 1, ju + 1):
                    A[i, k] -= l * A[j, k]
    return piv, ok


@_jit
def lu_solve(LU: np.ndarray, piv: np.ndarray, b: np.ndarray) -> np.ndarray:
    # pragma: no cover - compiled
    """Solve A x = b (b (n, 3)) with the factors of :func:`band_lu` (``dgbtrs``, N).
    The three columns go through each step together (independent chains, so the CPU
    overlaps them); each column sees the operations of a column-by-column solve in the
    same order."""
    n = b.shape[0]
    x = b.copy()
    for j in range(n - 1):  # L, with the interchanges in order
        p = piv[j]
        if p != j:
            for c in range(3):
                tmp = x[j, c]
                x[j, c] = x[p, c]
                x[p, c] = tmp
        x0 = x[j, 0]
        x1 = x[j, 1]
        x2 = x[j, 2]
        for i in range(j + 1, min(n - 1, j + KL) + 1):
            lij = LU[i, j]
            x[i, 0] -= lij * x0
            x[i, 1] -= lij * x1
            x[i, 2] -= lij * x2
    for j in range(n - 1, -1, -1):  # U, column-oriented back substitution
        d = LU[j, j]
        x0 = x[j, 0] / d
        x1 = x[j, 1] / d
        x2 = x[j, 2] / d
        x[j, 0] = x0
        x[j, 1] = x1
        x[j, 2] = x2
        for i in range(max(0, j - KL - KU), j):
            u = LU[i, j]
            x[i, 0] -= x0 * u
            x[i, 1] -= x1 * u
            x[i, 2] -= x2 * u
    return x


@_jit
def lu_solve_T(LU: np.ndarray, piv: np.ndarray, b: np.ndarray) -> np.ndarray:
    # pragma: no cover - compiled
    """Solve Aᵀ x = b (b (n, 3)) with the factors of :func:`band_lu` (``dgbtrs``, T),
    the three columns together as in :func:`lu_solve`."""
    n = b.shape[0]
    x = b.copy()
    for j in range(n):  # Uᵀ, forward
        s0 = x[j, 0]
        s1 = x[j, 1]
        s2 = x[j, 2]
        for i in range(max(0, j - KL - KU), j):
            u = LU[i, j]
            s0 -= u * x[i, 0]
            s1 -= u * x[i, 1]
            s2 -= u * x[i, 2]
        d = LU[j, j]
        x[j, 0] = s0 / d
        x[j, 1] = s1 / d
        x[j, 2] = s2 / d
    for j in range(n - 2, -1, -1):  # Lᵀ, backward, then undo the interchange
        last = min(n - 1, j + KL)
        s0 = x[j, 0]
        s1 = x[j, 1]
        s2 = x[j, 2]
        for i in range(j + 1, last + 1):
            lij = LU[i, j]
            s0 -= lij * x[i, 0]
            s1 -= lij * x[i, 1]
            s2 -= lij * x[i, 2]
        x[j, 0] = s0
        x[j, 1] = s1
        x[j, 2] = s2
        p = piv[j]
        if p != j:
            for c in range(3):
                tmp = x[j, c]
                x[j, c] = x[p, c]
                x[p, c] = tmp
    return x


@_jit
def minco_rhs(head: np.ndarray, tail: np.ndarray, q: np.ndarray) -> np.ndarray:
    # pragma: no cover - compiled
    """b(q, head, tail) (6M, 3) for M - 1 = len(q) interior waypoints."""
    M = q.shape[0] + 1
    n = 6 * M
    b = np.zeros((n, 3))
    for r in range(3):
        for x in range(3):
            b[r, x] = head[r, x]
            b[n - 3 + r, x] = tail[r, x]
    for i in range(M - 1):
        for x in range(3):
            b[6 * i + 5, x] = q[i, x]
    return b


@_jit
def minco_set(head: np.ndarray, tail: np.ndarray, q: np.ndarray, T: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    # pragma: no cover - compiled
    """(coefficients (M, 6, 3), T powers (M, 6), LU, pivots, ok) of MINCO at (q, T)."""
    M = T.shape[0]
    Tp = tpow(T)
    LU = build_A(Tp)
    piv, ok = band_lu(LU)
    if not ok:
        return np.zeros((M, 6, 3)), Tp, LU, piv, False
    c = lu_solve(LU, piv, minco_rhs(head, tail, q))
    return c.reshape(M, 6, 3), Tp, LU, piv, True


@_jit
def minco_propagate(LU: np.ndarray, piv: np.ndarray, c: np.ndarray, Tp: np.ndarray,
                    dc: np.ndarray, dT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # pragma: no cover - compiled
    """(dF/dq (M-1, 3), dF/dT (M,)) from the partials (∂F/∂c (M, 6, 3), ∂F/∂T (M,)):
    G = A⁻ᵀ ∂F/∂c, dF/dq_i = G[6i+5], dF/dT_i = ∂F/∂T_i − ⟨G, (∂A/∂T_i) c⟩ (minco.md §2)."""
    M = Tp.shape[0]
    n = 6 * M
    G = lu_solve_T(LU, piv, dc.reshape(n, 3))
    out = dT.copy()
    # derivatives of order 1..5 of every piece at its end
    D = np.zeros((M, 5, 3))
    for i in range(M):
        for r in range(5):
            d = r + 1
            for x in range(3):
                s = 0.0
                for k in range(d, 6):
                    s += (_FALL[d, k] * Tp[i, k - d]) * c[i, k, x]
                D[i, r, x] = s
    for i in range(M - 1):
        # junction rows r..r+5 meet p⁽⁴⁾, p⁽⁵⁾, ṗ, ṗ, p̈, p⁽³⁾ of piece i at T_i
        r0 = 6 * i + 3
        s = 0.0
        for row, o in ((0, 3), (1, 4), (2, 0), (3, 0), (4, 1), (5, 2)):
            for x in range(3):
                s += G[r0 + row, x] * D[i, o, x]
        out[i] -= s
    s = 0.0
    for row in range(3):
        for x in range(3):
            s += G[n - 3 + row, x] * D[M - 1, row, x]
    out[M - 1] -= s
    dq = np.empty((M - 1, 3))
    for i in range(M - 1):
        for x in range(3):
            dq[i, x] = G[6 * i + 5, x]
    return dq, out


@_jit
def jerk_energy(c: np.ndarray, Tp: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    # pragma: no cover - compiled
    """E = Σ_i tr(c_iᵀ Q(T_i) c_i) and (∂E/∂c, ∂E/∂T) (minco.md §2)."""
    M = Tp.shape[0]
    E = 0.0
    dc = np.zeros((M, 6, 3))
    dT = np.zeros(M)
    for i in range(M):
        for a in range(3, 6):
            for x in range(3):
                qc = 0.0
                for b in range(3, 6):
                    qab = (_FALL[3, a] * _FALL[3, b] / (a + b - 5)) * Tp[i, a + b - 5]
                    qc += qab * c[i, b, x]
                E += c[i, a, x] * qc
                dc[i, a, x] = 2.0 * qc
        s = 0.0
        for x in range(3):
            j3 = 0.0
            for a in range(3, 6):
                j3 += (_FALL[3, a] * Tp[i, a - 3]) * c[i, a, x]
            s += j3 * j3
        dT[i] = s
    return E, dc, dT


@_jit
def phi(x: float, mu: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """Smoothed L1 φ_μ(x) and φ'_μ(x) (minco.md §5; costs.smoothed_l1)."""
    r = min(max(x * (1.0 / mu), 0.0), 1.0)
    r2 = r * r
    if x >= mu:
        return x - 0.5 * mu, (3.0 - 2.0 * r) * r2
    return (mu - 0.5 * x) * r2 * r, (3.0 - 2.0 * r) * r2


@_jit
def _phi_div(x: float, mu: float) -> tuple[float, float]:  # pragma: no cover - compiled
    # smoothed L1 of the duration bounds (costs._phi is this function's Python source)
    if x <= 0.0:
        return 0.0, 0.0
    if x >= mu:
        return x - 0.5 * mu, 1.0
    r = x / mu
    return (mu - 0.5 * x) * r * r * r, (3.0 - 2.0 * r) * r * r


@_jit
def _searchsorted_right(a: np.ndarray, v: float) -> int:  # pragma: no cover - compiled
    # numpy's binary search (side="right"), so a not-quite-sorted array gives its answer
    lo = 0
    hi = a.shape[0]
    while lo < hi:
        mid = lo + ((hi - lo) >> 1)
        if v < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _threat_sums(cols, p0T: np.ndarray, v0T: np.ndarray, dt: np.ndarray, Ts: np.ndarray,
                 Z, consts, has_d: bool, has_gap: bool, has_v: bool, fade: bool) -> None:
    # pragma: no cover - compiled
    # J_d (eq. 8) and J_v (eq. 10) summed into Z = (z0, z1, z2, G0, G1, G2, V0, V1, V2)
    # over the threats l = 0, 1, ... for every sample of ``cols``. Inlined with literal
    # flags, the branches on them fold away and the sample loop has no conditional
    # store, so LLVM vectorises it (elementwise, without reassociating); each sample's
    # sums are kept in locals and stored once per threat, in the same order as before.
    px, py, pz, ux, uy, uz, ts, st = cols
    z0, z1, z2, G0, G1, G2, V0, V1, V2 = Z
    wd, wv, gap, v_max, g, alpha, beta, gamma, R_s, eps, taper, K = consts
    S = px.shape[0]
    c2 = 2.0 * wd * gap / K
    cfade = -6.0 * wv / taper
    for l in range(dt.shape[0]):
        vx = v0T[0, l]
        vy = v0T[1, l]
        vz = v0T[2, l]
        ax = p0T[0, l]
        ay = p0T[1, l]
        az = p0T[2, l]
        dtl = dt[l]
        Tsl = Ts[l]
        vh2 = vx * vx + vy * vy
        for s in range(S):
            a0 = z0[s]
            a1 = z1[s]
            a2 = z2[s]
            e0 = G0[s]
            e1 = G1[s]
            e2 = G2[s]
            b0 = V0[s]
            b1 = V1[s]
            b2 = V2[s]
            th = ts[s] + dtl
            d0 = px[s] - ax - vx * th
            d1 = py[s] - ay - vy * th
            d2 = pz[s] - az - vz * th + (0.5 * g) * (th * th)
            # eq. 2 inlined (threat.ballistic.predict / predict_velocity)
            n = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-12)
            vpz = vz - g * th
            if has_d:
                h = (alpha * th + beta) * th + gamma + R_s - n
                rate = (2.0 * alpha) * th + beta
                sp = math.sqrt(vh2 + vpz * vpz)
                if has_gap:
                    h += (gap * st[s]) * (sp + v_max)
                    rate -= ((gap * g) * st[s]) * vpz / max(sp, 1e-12)
                if th > Tsl or not h > 0.0:
                    h = 0.0  # landed, or outside the grown envelope: eq. 8 hinge
                if has_gap:
                    a2 += h * (sp + v_max) * c2
                a0 += h * h * wd
                hn = h / n * (-2.0 * wd)
                e0 += hn * d0
                e1 += hn * d1
                e2 += hn * d2
                a1 += h * rate * (2.0 * wd) - hn * (d0 * vx + d1 * vy + d2 * vpz)
            if has_v:
                r0 = ux[s] - vx
                r1 = uy[s] - vy
                r2 = uz[s] - vz + g * th
                ine = 1.0 / (n + eps)
                u = (r0 * d0 + r1 * d1 + r2 * d2) * ine
                if fade:
                    xw = min(max((Tsl - th) * (1.0 / taper), 0.0), 1.0)
                    wu = (wv * (3.0 - 2.0 * xw) * xw * xw) * u
                    a1 += (cfade * xw * (1.0 - xw)) * u * u
                else:
                    wu = wv * u
                a0 += wu * u
                tw = 2.0 * wu * ine
                b0 += tw * d0
                b1 += tw * d1
                b2 += tw * d2
                un = u / n
                q0 = r0 - un * d0
                q1 = r1 - un * d1
                q2 = r2 - un * d2
                e0 += tw * q0
                e1 += tw * q1
                e2 += tw * q2
                a1 += tw * (g * d2 - (q0 * vx + q1 * vy + q2 * vpz))
            z0[s] = a0
            z1[s] = a1
            z2[s] = a2
            G0[s] = e0
            G1[s] = e1
            G2[s] = e2
            V0[s] = b0
            V1[s] = b1
            V2[s] = b2


#: order of the scalars in the ``params`` vector of :func:`uad_eval`
PARAMS = ("w_s", "w_t", "w_f_chi_f", "w_o_chi_o", "w_d_chi_d", "w_v_chi_v", "epsilon",
          "gap", "v_max", "a_max", "mu", "taper", "clearance", "T_cover", "T_max", "K",
          "alpha", "beta", "gamma", "R_s", "gravity")


@_jit
def uad_eval(x: np.ndarray, ends: np.ndarray, thr: np.ndarray, obstacles: np.ndarray,
             params: np.ndarray) -> tuple[float, np.ndarray]:  # pragma: no cover - compiled
    """Eq. 6 and its gradient over x = [q (M-1)×3 row-major, τ (M)] (see
    :class:`dodgelab.planning.uad.UadObjective`, whose numpy code is the reference).

    ``ends`` (2, 3, 3): head and tail states; ``thr`` (8, L): rows Δt_{p,l}, p0 (3), v0
    (3), T_s of the threats; ``obstacles`` (n, 7): [0, centre, radius, 0, 0] (sphere) or
    [1, lo, hi] (box); ``params``: the scalars named by :data:`PARAMS`. A non-finite x
    or a singular MINCO system gives (inf, zeros).
    """
    w_s = params[0]
    w_t = params[1]
    wf = params[2]
    wo = params[3]
    wd = params[4]
    wv = params[5]
    eps = params[6]
    gap = params[7]
    v_max = params[8]
    a_max = params[9]
    mu = params[10]
    taper = params[11]
    clearance = params[12]
    T_cover = params[13]
    T_max = params[14]
    K = int(params[15])
    alpha = params[16]
    beta = params[17]
    gamma = params[18]
    R_s = params[19]
    g = params[20]
    head = ends[0]
    tail = ends[1]
    dt = thr[0]
    p0T = thr[1:4]
    v0T = thr[4:7]
    Ts = thr[7]
    grad = np.zeros(x.shape[0])
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return np.inf, grad
    nx = x.shape[0]
    M = (nx + 3) // 4
    nq = 3 * (M - 1)
    q = np.empty((M - 1, 3))
    for i in range(M - 1):
        for k in range(3):
            q[i, k] = x[3 * i + k]
    T = np.empty(M)
    dTdtau = np.empty(M)
    for i in range(M):
        tau = x[nq + i]
        if tau > 0:
            T[i] = (0.5 * tau + 1.0) * tau + 1.0
            dTdtau[i] = tau + 1.0
        else:
            den = (0.5 * tau - 1.0) * tau + 1.0
            T[i] = 1.0 / den
            dTdtau[i] = (1.0 - tau) / (den * den)
    c, Tp, LU, piv, ok = minco_set(head, tail, q, T)
    if not ok:
        return np.inf, grad
    E, dcE, dTE = jerk_energy(c, Tp)

    # --- samples: s_j = (j/K) T_i, trapezoid weights ω_j T_i / K (minco.md §4) ----------
    K1 = K + 1
    frac = np.empty(K1)
    omega = np.ones(K1)
    omega[0] = 0.5
    omega[K] = 0.5
    for j in range(K1):
        frac[j] = j / K
    # B̂[d, j, k] = FALLING[d, k] · frac_j^(k−d)
    Bh = np.zeros((4, K1, 6))
    fp = np.empty(6)
    for j in range(K1):
        fp[0] = 1.0
        for k in range(1, 6):
            fp[k] = fp[k - 1] * frac[j]
        for d in range(4):
            for k in range(d, 6):
                Bh[d, j, k] = _FALL[d, k] * fp[k - d]
    N = M * K1
    X = np.zeros((4, N, 3))  # position, velocity, acceleration, jerk per sample
    Bs = np.zeros((3, N, 6))  # β_d(s_j) rows for d = 0..2
    W = np.empty(N)
    tau_s = np.empty(N)
    step = np.empty(N)
    bk = np.empty(6)
    cs = 0.0
    for i in range(M):
        cs += T[i]
        start = cs - T[i]
        for j in range(K1):
            s = i * K1 + j
            W[s] = omega[j] * (T[i] / K)
            tau_s[s] = start + T[i] * frac[j]
            step[s] = T[i] / K
            for d in range(4):
                for k in range(6):
                    bk[k] = Bh[d, j, k] * Tp[i, k - d if k >= d else 0]
                if d < 3:
                    for k in range(6):
                        Bs[d, s, k] = bk[k]
                # the three coordinates' sums together, each over k in order
                a0 = 0.0
                a1 = 0.0
                a2 = 0.0
                for k in range(6):
                    a0 += bk[k] * c[i, k, 0]
                    a1 += bk[k] * c[i, k, 1]
                    a2 += bk[k] * c[i, k, 2]
                X[d, s, 0] = a0
                X[d, s, 1] = a1
                X[d, s, 2] = a2

    # --- integrands: value, ∂/∂p, ∂/∂v, ∂/∂a, ∂/∂t, ∂/∂T_i per sample -----------------
    P = np.zeros(N)
    gpos = np.zeros((N, 3))
    gvel = np.zeros((N, 3))
    gacc = np.zeros((N, 3))
    dPdt = np.zeros(N)
    dPdT = np.zeros(N)
    vm2 = v_max * v_max
    am2 = a_max * a_max
    for s in range(N):  # J_f: GCOPTER feasibility
        v0 = X[1, s, 0]
        v1 = X[1, s, 1]
        v2 = X[1, s, 2]
        a0 = X[2, s, 0]
        a1 = X[2, s, 1]
        a2 = X[2, s, 2]
        fv, dv = phi(v0 * v0 + v1 * v1 + v2 * v2 - vm2, mu)
        fa, da = phi(a0 * a0 + a1 * a1 + a2 * a2 - am2, mu)
        P[s] = wf * (fv + fa)
        dv *= 2.0 * wf
        da *= 2.0 * wf
        for xx in range(3):
            gvel[s, xx] = dv * X[1, s, xx]
            gacc[s, xx] = da * X[2, s, xx]
    nob = obstacles.shape[0]
    if nob:  # J_o: static obstacles
        for s in range(N):
            Po = 0.0
            go = np.zeros(3)
            for o in range(nob):
                grd = np.zeros(3)
                if obstacles[o, 0] == 0.0:
                    rr = np.empty(3)
                    s2 = 0.0
                    for xx in range(3):
                        rr[xx] = X[0, s, xx] - obstacles[o, 1 + xx]
                        s2 += rr[xx] * rr[xx]
                    nn = max(math.sqrt(s2), 1e-12)
                    sd = nn - obstacles[o, 4]
                    for xx in range(3):
                        grd[xx] = rr[xx] / nn
                else:
                    ex = np.empty(3)
                    rr = np.empty(3)
                    so = 0.0
                    for xx in range(3):
                        lo = obstacles[o, 1 + xx]
                        hi = obstacles[o, 4 + xx]
                        rr[xx] = X[0, s, xx] - 0.5 * (lo + hi)
                        ex[xx] = abs(rr[xx]) - 0.5 * (hi - lo)
                        ox = max(ex[xx], 0.0)
                        so += ox * ox
                    no = math.sqrt(so)
                    kmax = 0
                    for xx in range(1, 3):
                        if ex[xx] > ex[kmax]:
                            kmax = xx
                    emax = ex[kmax]
                    sd = no if emax > 0 else emax
                    for xx in range(3):
                        sg = 1.0 if rr[xx] > 0 else (-1.0 if rr[xx] < 0 else 0.0)
                        if emax > 0:
                            grd[xx] = sg * max(ex[xx], 0.0) / max(no, 1e-12)
                        else:
                            grd[xx] = sg if xx == kmax else 0.0
                f, df = phi(clearance - sd, mu)
                Po += f
                for xx in range(3):
                    go[xx] -= df * grd[xx]
            P[s] += wo * Po
            for xx in range(3):
                gpos[s, xx] += wo * go[xx]
    L = dt.shape[0]
    has_T = False
    if L:  # J_d (eq. 8) and J_v (eq. 10) over the threats in flight
        horizon = Ts[0] - dt[0]
        first = horizon
        for l in range(1, L):
            hl = Ts[l] - dt[l]
            horizon = max(horizon, hl)
            first = min(first, hl)
        S = _searchsorted_right(tau_s, horizon)
        fade = S > 0 and not (tau_s[S - 1] <= first - taper)
        has_T = wd != 0.0 and gap > 0.0 and S > 0
        # structure of arrays over the samples: the inner loop runs over samples for one
        # threat at a time, so each sample's sums still go l = 0, 1, ... in order while
        # the loop body is elementwise (LLVM vectorises it without reassociating)
        px = X[0, :S, 0].copy()
        py = X[0, :S, 1].copy()
        pz = X[0, :S, 2].copy()
        ux = X[1, :S, 0].copy()
        uy = X[1, :S, 1].copy()
        uz = X[1, :S, 2].copy()
        ts = tau_s[:S].copy()
        st = step[:S].copy()
        z0 = np.zeros(S)
        z1 = np.zeros(S)
        z2 = np.zeros(S)
        G0 = np.zeros(S)
        G1 = np.zeros(S)
        G2 = np.zeros(S)
        V0 = np.zeros(S)
        V1 = np.zeros(S)
        V2 = np.zeros(S)
        Z = (z0, z1, z2, G0, G1, G2, V0, V1, V2)
        cols = (px, py, pz, ux, uy, uz, ts, st)
        consts = (wd, wv, gap, v_max, g, alpha, beta, gamma, R_s, eps, taper, K)
        if wd != 0.0 and gap > 0.0 and wv != 0.0:  # the planner's case: no branch but fade
            _threat_sums(cols, p0T, v0T, dt, Ts, Z, consts, True, True, True, fade)
        else:
            _threat_sums(cols, p0T, v0T, dt, Ts, Z, consts, wd != 0.0, gap > 0.0,
                         wv != 0.0, fade)
        for s in range(S):
            P[s] += z0[s]
            dPdt[s] = z1[s]
            dPdT[s] = z2[s]
            gpos[s, 0] += G0[s]
            gpos[s, 1] += G1[s]
            gpos[s, 2] += G2[s]
            gvel[s, 0] += V0[s]
            gvel[s, 1] += V1[s]
            gvel[s, 2] += V2[s]

    # --- integrate (costs.integrate) ---------------------------------------------------
    Jp = 0.0
    dc = np.zeros((M, 6, 3))
    dT = np.zeros(M)
    per_piece = np.zeros(M)
    for i in range(M):
        sP = 0.0
        for j in range(K1):
            s = i * K1 + j
            Ws = W[s]
            Jp += Ws * P[s]
            sP += P[s] * omega[j]
            ch = 0.0
            for xx in range(3):
                g0 = Ws * gpos[s, xx]
                g1 = Ws * gvel[s, xx]
                g2 = Ws * gacc[s, xx]
                for k in range(6):
                    dc[i, k, xx] += Bs[0, s, k] * g0 + Bs[1, s, k] * g1 + Bs[2, s, k] * g2
                ch += g0 * X[1, s, xx] + g1 * X[2, s, xx] + g2 * X[3, s, xx]
            if L:
                wt = Ws * dPdt[s]
                ch += wt
                per_piece[i] += wt
            dT[i] += ch * frac[j]
            if has_T:
                dT[i] += Ws * dPdT[s]
        dT[i] += sP / K
    if L:
        later = 0.0
        for i in range(M - 1, 0, -1):  # every later piece's sample times move with T_i
            later += per_piece[i]
            dT[i - 1] += later

    # --- J_c, J_s, J_t and the total (eq. 6) ------------------------------------------
    Tu = 0.0
    for i in range(M):
        Tu += T[i]
    f1, d1 = _phi_div(T_cover - Tu, mu)
    f2, d2 = _phi_div(Tu - T_max, mu)
    J = w_s * E + w_t * Tu + Jp + wf * (f1 + f2)
    for i in range(M):
        for k in range(6):
            for xx in range(3):
                dc[i, k, xx] += w_s * dcE[i, k, xx]
        dT[i] += w_s * dTE[i] + wf * (d2 - d1) + w_t
    dq, dTt = minco_propagate(LU, piv, c, Tp, dc, dT)
    for i in range(M - 1):
        for xx in range(3):
            grad[3 * i + xx] = dq[i, xx]
    for i in range(M):
        grad[nq + i] = dTt[i] * dTdtau[i]
    return J, grad


@_jit
def _margin_at(e0: float, e1: float, e2: float, px: np.ndarray, py: np.ndarray,
               pz: np.ndarray, rr: np.ndarray, v: np.ndarray) -> tuple[float, int]:
    # pragma: no cover - compiled
    # min over the flattened (time, threat) points of ‖e − p_pro‖ − radius and the first
    # point that has it (−1 if none is below inf): the distances in one loop without a
    # reduction (it vectorises), then their minimum (no reassociation)
    N = px.shape[0]
    for j in range(N):
        r0 = e0 - px[j]
        r1 = e1 - py[j]
        r2 = e2 - pz[j]
        v[j] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) - rr[j]
    m = np.inf
    jm = -1
    for j in range(N):
        if v[j] < m:
            m = v[j]
            jm = j
    return m, jm


@_jit
def _point_margin(e0: float, e1: float, e2: float, px: np.ndarray, py: np.ndarray,
                  pz: np.ndarray, rr: np.ndarray, j: int) -> float:
    # pragma: no cover - compiled
    # v[j] of :func:`_margin_at`, the same operations
    r0 = e0 - px[j]
    r1 = e1 - py[j]
    r2 = e2 - pz[j]
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) - rr[j]


@_jit
def _flat_points(pp: np.ndarray, rad: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # pragma: no cover - compiled
    N = pp.shape[1] * pp.shape[2]
    return (pp[0].copy().reshape(N), pp[1].copy().reshape(N), pp[2].copy().reshape(N),
            rad.copy().reshape(N))


@_jit
def escape_margins(p0: np.ndarray, dirs: np.ndarray, D: np.ndarray, pp: np.ndarray,
                   rad: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """min over (time, threat) of ‖p0 + D_b n_a − p_pro‖ − radius for every direction
    ``dirs[a]`` (A, 3) and distance ``D[b]``: (A, B). ``pp`` (3, n, L), ``rad`` (n, L)."""
    A = dirs.shape[0]
    B = D.shape[0]
    px, py, pz, rr = _flat_points(pp, rad)
    v = np.empty(px.shape[0])
    out = np.full((A, B), np.inf)
    for a in range(A):
        for b in range(B):
            out[a, b] = _margin_at(p0[0] + D[b] * dirs[a, 0], p0[1] + D[b] * dirs[a, 1],
                                   p0[2] + D[b] * dirs[a, 2], px, py, pz, rr, v)[0]
    return out


@_jit
def escape_grid(S: np.ndarray, p0: np.ndarray, v0: np.ndarray, dt: np.ndarray,
                Ts: np.ndarray, coef: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # pragma: no cover - compiled
    """The escape guesses' grid over each threat's flight: θ = S_i (T_s − Δt) + Δt
    (n, L), eq. 2's position and velocity there (3, n, L) and R(θ) + R_s (eq. 3) (n, L),
    with ``coef`` = (α, β, γ, R_s, g). The same operations, in the same order, as
    ``ThreatSet.state`` / ``ThreatSet.radius`` on that θ (the tests compare the bits)."""
    n = S.shape[0]
    L = dt.shape[0]
    alpha, beta, gamma, R_s, g = coef[0], coef[1], coef[2], coef[3], coef[4]
    theta = np.empty((n, L))
    pp = np.empty((3, n, L))
    vp = np.empty((3, n, L))
    rad = np.empty((n, L))
    hg = 0.5 * g
    for i in range(n):
        for l in range(L):
            th = S[i] * (Ts[l] - dt[l]) + dt[l]
            theta[i, l] = th
            pp[0, i, l] = p0[l, 0] + v0[l, 0] * th
            pp[1, i, l] = p0[l, 1] + v0[l, 1] * th
            pp[2, i, l] = (p0[l, 2] + v0[l, 2] * th) - hg * th * th
            vp[0, i, l] = v0[l, 0]
            vp[1, i, l] = v0[l, 1]
            vp[2, i, l] = v0[l, 2] - g * th
            rad[i, l] = ((alpha * th + beta) * th + gamma) + R_s
    return theta, pp, vp, rad


@_jit
def eval_pieces(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray, order: int) -> np.ndarray:
    # pragma: no cover - compiled
    """Derivative ``order`` of the piecewise quintic at times ``t`` (n,) from the start of
    the first piece, clamped to [0, ΣT]: (n, 3) (see :func:`minco.eval_pieces`)."""
    M = T.shape[0]
    ends = np.empty(M)
    acc = 0.0
    for i in range(M):
        acc += T[i]
        ends[i] = acc
    n = t.shape[0]
    out = np.empty((n, 3))
    tp = np.empty(6)
    for s in range(n):
        tc = t[s]
        if tc == tc:  # not NaN (a NaN stays NaN and lands in the last piece)
            tc = min(max(tc, 0.0), ends[M - 1])
        i = min(_searchsorted_right(ends, tc), M - 1)
        local = tc - (ends[i] - T[i])
        tp[0] = 1.0
        for k in range(1, 6):
            tp[k] = tp[k - 1] * local
        for x in range(3):
            v = 0.0
            for k in range(order, 6):
                v += (_FALL[order, k] * tp[k - order]) * coeffs[i, k, x]
            out[s, x] = v
    return out


#: order of the scalars in the ``lp`` vector of :func:`uad_lbfgs` (fields of
#: :class:`dodgelab.planning.lbfgs.LbfgsParams`; ``interpolate`` as 0/1)
LBFGS_PARAMS = ("past", "delta", "g_epsilon", "max_iterations", "max_linesearch",
                "min_step", "max_step", "f_dec_coeff", "s_curv_coeff", "cautious_factor",
                "machine_prec", "interpolate")

#: ``status`` codes of :func:`uad_lbfgs`, in the order of these names in lbfgs.py
LBFGS_STATUS = ("converged", "gradient", "max_iterations", "linesearch_failed", "not_finite")


@_jit
def _lbfgs_push(S: np.ndarray, Y: np.ndarray, RHO: np.ndarray, k: int, s: np.ndarray,
                y: np.ndarray, rho: float) -> int:  # pragma: no cover - compiled
    # lbfgs._Pairs.push: drop the oldest pair when full, append (s, y, ρ); returns k
    m = S.shape[0]
    if k == m:
        for i in range(m - 1):
            S[i] = S[i + 1]
            Y[i] = Y[i + 1]
            RHO[i] = RHO[i + 1]
        k -= 1
    S[k] = s
    Y[k] = y
    RHO[k] = rho
    return k + 1


@_jit
def uad_lbfgs(x0: np.ndarray, ends: np.ndarray, thr: np.ndarray, obstacles: np.ndarray,
              params: np.ndarray, mem_S: np.ndarray, mem_Y: np.ndarray, m: int,
              lp: np.ndarray, f0: float, g0: np.ndarray):  # pragma: no cover - compiled
    """:func:`dodgelab.planning.lbfgs.minimize` of :func:`uad_eval` in one compiled call,
    operation for operation (the Python function is the reference the tests compare
    against: same iterates, evaluations and memory to the last bit).

    ``mem_S``/``mem_Y`` (r, n): curvature pairs to seed (already cut to the newest m of
    the right shape); ``lp``: the settings named by :data:`LBFGS_PARAMS`; ``(f0, g0)``:
    :func:`uad_eval` at ``x0`` when the caller already has it (``g0`` of length 0 when
    not; the evaluation counts in ``n_evals`` either way, as the reference's). Returns
    (x, f, g, n_iter, n_evals, status index into :data:`LBFGS_STATUS`, S, Y, k): the
    memory is the first k rows of S and Y.
    """
    past = int(lp[0])
    delta = lp[1]
    g_eps = lp[2]
    max_it = int(lp[3])
    max_ls = int(lp[4])
    min_step = lp[5]
    max_step = lp[6]
    c1 = lp[7]
    c2 = lp[8]
    cautious = lp[9]
    mprec = lp[10]
    interp = lp[11] != 0.0
    n = x0.shape[0]
    S = np.empty((m, n))
    Y = np.empty((m, n))
    RHO = np.empty(m)
    k = 0
    x = x0.copy()
    if g0.shape[0] == n:  # the same call at the same x0 would give these bits again
        f = f0
        g = g0.copy()
    else:
        f, g = uad_eval(x, ends, thr, obstacles, params)
    n_evals = 1
    finite = math.isfinite(f)
    for i in range(n):
        if not math.isfinite(g[i]):
            finite = False
    if not finite:
        return x, f, g, 0, n_evals, 4, S, Y, -1
    for r in range(mem_S.shape[0]):
        sy = _dot(mem_S[r], mem_Y[r])
        if sy > 0.0:
            k = _lbfgs_push(S, Y, RHO, k, mem_S[r], mem_Y[r], 1.0 / sy)
    nh = past + 1 if past > 0 else 1
    hist = np.empty(nh)  # the newest ≤ past + 1 costs, a ring
    hist[0] = f
    n_hist = 1
    if math.sqrt(_dot(g, g)) == 0.0:
        return x, f, g, 0, n_evals, 1, S, Y, k
    xt = np.empty(n)
    d = _two_loop(g, S[:k], Y[:k], RHO[:k])  # −H g (lbfgs._Pairs.direction)
    if _dot(d, g) >= 0.0:
        k = 0
        for t in range(n):
            d[t] = -g[t]
    step = 1.0 if k else 1.0 / math.sqrt(_dot(d, d))
    it = 0
    status = 2
    while True:
        # --- the Lewis–Overton weak-Wolfe line search (lbfgs._line_search) ----------
        dg0 = _dot(g, d)
        lo = 0.0
        hi = np.inf
        f_lo = f
        dg_lo = dg0
        f_hi = np.inf
        evals = 0
        ok = False
        ft = f
        gt = g
        while True:
            for t in range(n):
                xt[t] = x[t] + step * d[t]
            ft, gt = uad_eval(xt, ends, thr, obstacles, params)
            evals += 1
            if not math.isfinite(ft):
                hi = step
                f_hi = np.inf
            elif ft > f + c1 * step * dg0:
                hi = step
                f_hi = ft
            else:
                dgt = _dot(gt, d)
                if dgt < c2 * dg0:
                    lo = step
                    f_lo = ft
                    dg_lo = dgt
                else:
                    ok = True
                    break
            if evals >= max_ls:
                break
            if math.isfinite(hi):
                if hi - lo < mprec * hi:
                    break
                w = hi - lo
                mid = lo + 0.5 * w
                step = mid
                if interp and math.isfinite(f_hi):
                    curv = f_hi - f_lo - dg_lo * w
                    if curv > 0.0:
                        a = lo - 0.5 * dg_lo * w * w / curv
                        b = lo + 0.1 * w
                        if b > a:  # Python's max(a, b), then min(·, mid)
                            a = b
                        step = mid if mid < a else a
            else:
                s2 = 2.0 * step
                step = max_step if max_step < s2 else s2
                if step >= max_step:
                    break
            if step < min_step:
                break
        n_evals += evals
        if not ok:
            status = 3
            break
        # s = x_new − x, y = g_new − g into the free row of the memory below
        s_new = xt - x
        y_new = gt - g
        gprev = g
        x = xt.copy()
        f = ft
        g = gt
        it += 1
        hist[n_hist % nh] = f
        n_hist += 1
        if g_eps > 0:
            gx = math.sqrt(_dot(x, x))
            if math.sqrt(_dot(g, g)) / (gx if gx > 1.0 else 1.0) < g_eps:
                status = 1
                break
        if past > 0 and n_hist > past:
            fpast = hist[(n_hist - 1 - past) % nh]
            af = abs(f)
            if abs(fpast - f) / (af if af > 1.0 else 1.0) < delta:
                status = 0
                break
        if max_it and it >= max_it:
            status = 2
            break
        # cautious update (Li–Fukushima): keep the pair only with enough curvature
        sy = _dot(s_new, y_new)
        if sy > cautious * _dot(s_new, s_new) * math.sqrt(_dot(gprev, gprev)):
            k = _lbfgs_push(S, Y, RHO, k, s_new, y_new, 1.0 / sy)
        d = _two_loop(g, S[:k], Y[:k], RHO[:k])
        if _dot(d, g) >= 0.0:  # not a descent direction: restart from steepest descent
            k = 0
            for t in range(n):
                d[t] = -g[t]
            nd = math.sqrt(_dot(d, d))
            step = 1.0 / (1e-300 if nd < 1e-300 else nd)  # Python's max(nd, 1e-300)
        else:
            step = 1.0
    return x, f, g, it, n_evals, status, S, Y, k


@_jit
def _sorts_before(x: float, y: float) -> bool:  # pragma: no cover - compiled
    # numpy's sort order for floats: NaN after everything
    return x < y or (y != y and x == x)


@_jit
def escape_choice(p0: np.ndarray, pp: np.ndarray, vp: np.ndarray, rad: np.ndarray,
                  theta: np.ndarray, dt: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray,
                  D: np.ndarray, min_height: float, escape_margin: float):
    # pragma: no cover - compiled
    """The escape points of ``UadPlanner._escape_guesses`` (its numpy reference is in the
    tests): the most dangerous (time, threat) sample (first minimum of ‖p0 − p_pro‖ −
    radius, numpy's ``argmin``), the directions ``cos_a·side + sin_a·up`` across its
    velocity, points p0 + D_b n_a, their margins (:func:`escape_margins`' values, −inf
    below ``min_height``; computed only as far as the choice needs them), each
    direction's first clear distance, and the directions ordered as
    ``numpy.lexsort((−margin at it, first clear or 99))``.
    Returns (order (A,), first (A,), points (A, B, 3), time to the sample)."""
    n = pp.shape[1]
    L = pp.shape[2]
    bi = 0
    bl = 0
    best = np.inf
    found = False
    for i in range(n):  # numpy argmin: the first minimum, or the first NaN
        for l in range(L):
            d0 = p0[0] - pp[0, i, l]
            d1 = p0[1] - pp[1, i, l]
            d2 = p0[2] - pp[2, i, l]
            m = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - rad[i, l]
            if m != m:
                bi, bl, found = i, l, True
                break
            if m < best:
                best, bi, bl = m, i, l
        if found:
            break
    t_arr = theta[bi, bl] - dt[bl]
    v0 = vp[0, bi, bl]
    v1 = vp[1, bi, bl]
    v2 = vp[2, bi, bl]
    nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    nv = 1e-9 if nv < 1e-9 else nv  # Python's max(nv, 1e-9)
    h0 = v0 / nv
    h1 = v1 / nv
    h2 = v2 / nv
    s0 = -h1
    s1 = h0
    s2 = 0.0
    if math.sqrt(s0 * s0 + s1 * s1 + s2 * s2) < 1e-6:
        s0, s1, s2 = 1.0, 0.0, 0.0
    ns = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    s0 /= ns
    s1 /= ns
    s2 /= ns
    u0 = h1 * s2 - h2 * s1  # v̂ × side
    u1 = h2 * s0 - h0 * s2
    u2 = h0 * s1 - h1 * s0
    A = cos_a.shape[0]
    B = D.shape[0]
    dirs = np.empty((A, 3))
    for a in range(A):
        dirs[a, 0] = cos_a[a] * s0 + sin_a[a] * u0
        dirs[a, 1] = cos_a[a] * s1 + sin_a[a] * u1
        dirs[a, 2] = cos_a[a] * s2 + sin_a[a] * u2
    pts = np.empty((A, B, 3))
    for a in range(A):
        for b in range(B):
            for k in range(3):
                pts[a, b, k] = p0[k] + dirs[a, k] * D[b]
    # each direction's margins only up to its first clear distance (the later ones are
    # not used), and a distance is known not to be clear as soon as one point is closer
    # than escape_margin: the point that blocked the last distance is tried first. The
    # choices, and every margin used (at the first clear distance, or the last one when
    # none is clear), are those of the full grid of :func:`escape_margins`.
    px, py, pz, rr = _flat_points(pp, rad)
    v = np.empty(px.shape[0])
    first = np.empty(A, dtype=np.int64)
    key = np.empty(A, dtype=np.int64)
    neg = np.empty(A)
    jw = -1  # a point that kept an earlier distance from being clear
    for a in range(A):
        first[a] = -1
        m = -np.inf
        for b in range(B):
            if pts[a, b, 2] < min_height:  # do not dodge into the floor
                m = -np.inf
            else:
                e0 = p0[0] + D[b] * dirs[a, 0]
                e1 = p0[1] + D[b] * dirs[a, 1]
                e2 = p0[2] + D[b] * dirs[a, 2]
                if b < B - 1 and jw >= 0 and _point_margin(
                        e0, e1, e2, px, py, pz, rr, jw) < escape_margin:
                    continue  # not clear; its margin is not needed
                m, jm = _margin_at(e0, e1, e2, px, py, pz, rr, v)
                if m < escape_margin:
                    jw = jm
            if m >= escape_margin:
                first[a] = b
                break
        key[a] = first[a] if first[a] >= 0 else 99
        if first[a] < 0:
            first[a] = B - 1
        neg[a] = -m  # the margin at first[a] (the last one computed)
    order = np.arange(A)
    for a in range(1, A):  # stable insertion sort: by key, then by −margin
        o = order[a]
        j = a - 1
        while j >= 0 and (key[o] < key[order[j]] or (
                key[o] == key[order[j]] and _sorts_before(neg[o], neg[order[j]]))):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = o
    return order, first, pts, t_arr
