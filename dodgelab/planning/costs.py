"""The UAD cost terms of eq. 6 with analytic gradients w.r.t. coefficients and durations.

Every sampled cost is a composite trapezoid over K intervals per piece (minco.md §4):
J = Σ_i Σ_j ω_j Δ_i P_ij with Δ_i = T_i/K, ω_j = ½ at both ends and 1 otherwise.
Each term returns ``(J, ∂J/∂c (M, 6, 3), ∂J/∂T (M,))`` with the other argument held
fixed; :meth:`dodgelab.planning.minco.Minco.propagate` turns them into total
gradients w.r.t. waypoints and durations.

The terms are written as *integrands* (value and partials per sample) so the
planner can add them with their weights and integrate once per evaluation.

- J_s: jerk energy (MINCO closed form), J_t: Σ T_i.
- J_o: static obstacles (spheres, axis-aligned boxes), smoothed-L1 clearance violation.
- J_f: speed and acceleration limits, smoothed-L1 (GCOPTER).
- J_d (eq. 8): squared violation of R(θ) + R_s by the UAV–projectile distance.
- J_v (eq. 10): squared relative velocity along the separation, with ε.
- J_c: smoothed-L1 bounds on the total duration (not in the paper, see uad.py).

This numpy code is the reference of the compiled objective
(:func:`dodgelab.planning.kernels.uad_eval`); it calls no BLAS (``einsum``, not ``@``).

Eq. 8 and 10 are written as plain sums over the samples k = 0..K−1; here they carry
the same trapezoid weights ω_j Δ_i as every other penalty (their time-integral form,
as GCOPTER and EGO-Planner implement sampled penalties), so refining K or stretching
a piece does not change their scale.

J_d and J_v depend on the absolute sample time τ_ij = Σ_{k<i} T_k + (j/K) T_i, so
their ∂/∂T_k carries a term for every earlier duration (reverse cumulative sum).
The sums run over the candidates still in flight at the sample (0 ≤ θ ≤ T_s): R(θ)
is only defined there and a landed projectile threatens nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dodgelab.planning import kernels
from dodgelab.planning.minco import FALLING, jerk_energy, powers
from dodgelab.threat.ivory import ThreatSet

Grad = tuple[float, np.ndarray, np.ndarray]
V_TAPER_S = 0.1  # s: J_v fades out over the last 0.1 s of flight (uad.py module doc)
_GZ = np.array([0.0, 0.0, -1.0])  # direction of gravity


# --- smoothed L1 (minco.md §5) ---------------------------------------------------
def smoothed_l1(x: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """φ_μ(x) and φ'_μ(x): 0 for x ≤ 0, x³/μ² − x⁴/(2μ³) on (0, μ), x − μ/2 beyond."""
    x = np.asarray(x, dtype=float)
    if x.size and x.max() <= 0.0:  # the usual case: every limit respected
        return np.zeros_like(x), np.zeros_like(x)
    r = np.minimum(np.maximum(x * (1.0 / mu), 0.0), 1.0)
    r2 = r * r
    val = np.where(x >= mu, x - 0.5 * mu, (mu - 0.5 * x) * r2 * r)
    return val, (3.0 - 2.0 * r) * r2


# --- sampling --------------------------------------------------------------------
@dataclass
class Samples:
    """A trajectory sampled K+1 times per piece.

    ``x`` (4, M, K+1, 3): position, velocity, acceleration, jerk; ``B`` (4, M, K+1, 6)
    the matching β_d(s_j) rows; ``W`` (M, K+1) = ω_j T_i / K; ``tau`` (M, K+1) the time
    since the trajectory start; ``frac`` (K+1,) = j/K.
    """

    K: int
    T: np.ndarray
    frac: np.ndarray
    omega: np.ndarray
    W: np.ndarray
    tau: np.ndarray
    B: np.ndarray
    x: np.ndarray


_BHAT: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_PIDX = np.array([[max(k - d, 0) for k in range(6)] for d in range(4)])  # T power of β_d


def _basis(K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frac (K+1,), ω (K+1,), B̂ (4, 1, K+1, 6)) with β_d(s_j) = B̂[d, j] · T^{k-d}."""
    if K not in _BHAT:
        frac = np.arange(K + 1) / K
        omega = np.ones(K + 1)
        omega[0] = omega[-1] = 0.5
        Bh = np.zeros((4, 1, K + 1, 6))
        fp = powers(frac)
        for d in range(4):
            for k in range(d, 6):
                Bh[d, 0, :, k] = FALLING[d, k] * fp[:, k - d]
        _BHAT[K] = (frac, omega, Bh)
    return _BHAT[K]


def sample(coeffs: np.ndarray, T: np.ndarray, K: int, Tp: np.ndarray | None = None
           ) -> Samples:
    """Sample ``coeffs`` (M, 6, 3) with durations ``T`` at s_j = (j/K) T_i, j = 0..K
    (``Tp`` = T[:, None] ** arange(6) if already computed)."""
    frac, omega, Bh = _basis(K)
    if Tp is None:
        Tp = powers(T)
    B = Bh * Tp[:, _PIDX].transpose(1, 0, 2)[:, :, None, :]  # (4, M, K+1, 6)
    x = np.einsum("dmjk,mkx->dmjx", B, coeffs)  # (4, M, K+1, 3)
    Tc = T[:, None]
    start = np.cumsum(T) - T
    return Samples(K, T, frac, omega, omega * (Tc / K), start[:, None] + Tc * frac, B, x)


@dataclass
class Integrand:
    """Per-sample value ``P`` (M, K+1), partials ``g[d]`` (M, K+1, 3) w.r.t. position,
    velocity, acceleration (None = zero), ``dPdt`` (M, K+1), the partial w.r.t.
    absolute sample time, and ``dPdT`` (M, K+1), the partial w.r.t. the sample's own
    piece duration other than through the sample (None = no such dependence)."""

    P: np.ndarray
    g: list[np.ndarray | None]
    dPdt: np.ndarray | None = None
    dPdT: np.ndarray | None = None

    def __add__(self, other: Integrand) -> Integrand:
        """The sum of two integrands on the same samples."""

        def add(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
            if a is None:
                return b
            return a if b is None else a + b
        return Integrand(self.P + other.P, [add(a, b) for a, b in zip(self.g, other.g,
                                                                      strict=True)],
                         add(self.dPdt, other.dPdt), add(self.dPdT, other.dPdT))


def integrate(smp: Samples, itg: Integrand) -> Grad:
    """J = Σ ω_j Δ_i P_ij and its partials (minco.md §4, with the time-varying terms)."""
    W, K = smp.W, smp.K
    J = float(np.einsum("mj,mj->", W, itg.P))
    M = smp.T.shape[0]
    # ∂J/∂T_i: ∂Δ_i/∂T_i part, then the motion of each sample s_j = (j/K) T_i
    dT = np.einsum("mj,j->m", itg.P, smp.omega) / K
    ds = [d for d, gd in enumerate(itg.g) if gd is not None]
    if ds:
        # all orders at once: ∂J/∂c = Σ_d Bᵀ_d (W g_d), chain = Σ_d (W g_d)·x_{d+1}
        Wg = np.stack([itg.g[d] for d in ds])
        Wg *= W[..., None]
        full = len(ds) == 3  # slices, not fancy-index copies
        Bd = smp.B[:3] if full else smp.B[ds]  # (nd, M, K+1, 6)
        dc = np.einsum("dmjk,dmjx->mkx", Bd, Wg)
        chain = np.einsum("dmjx,dmjx->mj", Wg, smp.x[1:4] if full else smp.x[[d + 1 for d in ds]])
    else:
        dc = np.zeros((M, 6, 3))
        chain = np.zeros_like(W)
    if itg.dPdt is not None:
        Wt = W * itg.dPdt
        chain += Wt
        per_piece = Wt.sum(axis=1)
        later = np.cumsum(per_piece[::-1])[::-1]  # Σ_{i' ≥ i}
        dT[:-1] += later[1:]  # every later piece's sample times move with T_i
    dT += np.einsum("mj,j->m", chain, smp.frac)
    if itg.dPdT is not None:
        dT += np.sum(W * itg.dPdT, axis=1)
    return J, dc, dT


# --- J_f: speed and acceleration (GCOPTER feasibility) ---------------------------
def feasibility_integrand(smp: Samples, v_max: float, a_max: float, mu: float,
                          w: float = 1.0) -> Integrand:
    """P = w [φ_μ(‖v‖² − v_max²) + φ_μ(‖a‖² − a_max²)]."""
    va = smp.x[1:3]
    gva = np.einsum("dmjk,dmjk->dmj", va, va)  # ‖v‖², ‖a‖²
    gva[0] -= v_max * v_max
    gva[1] -= a_max * a_max
    out = Integrand(np.zeros(gva.shape[1:]), [None, None, None])
    if gva.max() > 0.0:
        f, df = smoothed_l1(gva, mu)
        out.P = w * (f[0] + f[1])
        df *= 2.0 * w
        for d in (0, 1):
            if df[d].max() > 0.0:
                out.g[d + 1] = df[d][..., None] * va[d]
    return out


# --- J_o: static obstacles -------------------------------------------------------
@dataclass(frozen=True)
class Sphere:
    """A static spherical obstacle."""

    center: np.ndarray
    radius: float


@dataclass(frozen=True)
class Box:
    """A static axis-aligned box obstacle between corners ``lo`` and ``hi``."""

    lo: np.ndarray
    hi: np.ndarray


Obstacle = Sphere | Box


def signed_distance(p: np.ndarray, ob: Obstacle) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance from points ``p`` (..., 3) to ``ob`` (negative inside) and its gradient."""
    if isinstance(ob, Sphere):
        r = p - np.asarray(ob.center, float)
        n = np.maximum(np.sqrt(np.sum(r * r, -1)), 1e-12)
        return n - ob.radius, r / n[..., None]
    lo, hi = np.asarray(ob.lo, float), np.asarray(ob.hi, float)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    r = p - c
    e = np.abs(r) - h  # per-axis excess
    out = np.maximum(e, 0.0)
    no = np.sqrt(np.sum(out * out, -1))
    emax = e.max(-1)
    sd = np.where(emax > 0, no, emax)
    g_out = np.sign(r) * out / np.maximum(no, 1e-12)[..., None]
    k = np.argmax(e, axis=-1)
    g_in = np.sign(r) * (np.arange(3) == k[..., None])
    return sd, np.where((emax > 0)[..., None], g_out, g_in)


def obstacle_integrand(smp: Samples, obstacles: Sequence[Obstacle], clearance: float,
                       mu: float, w: float = 1.0) -> Integrand:
    """P = w Σ_obstacles φ_μ(clearance − signed distance)."""
    p = smp.x[0]
    P = np.zeros(p.shape[:-1])
    g0 = np.zeros_like(p)
    for ob in obstacles:
        sd, n = signed_distance(p, ob)
        f, df = smoothed_l1(clearance - sd, mu)
        P += f
        g0 -= df[..., None] * n
    return Integrand(w * P, [w * g0, None, None])


# --- J_d (eq. 8) and J_v (eq. 10) ------------------------------------------------
def threat_integrand(smp: Samples, threats: ThreatSet, w_d: float, w_v: float,
                     eps: float, taper: float = V_TAPER_S, gap: float = 0.0,
                     v_max: float = 0.0) -> Integrand:
    """w_d·P_d + w_v·P_v summed over the threats in flight at each sample.

    P_d = [max(0, R(θ) + R_s + δ − ‖d‖)]² (eq. 8), P_v = (v_rel·d / (‖d‖ + ε))²
    (eq. 10), d = p_UAV(τ) − p_pro(θ), θ = τ + Δt_{p,l}; P_v fades out (C¹) over the
    last ``taper`` seconds before T_s. δ = gap·(‖v_pro(θ)‖ + v_max)·T_i/K bounds how
    much the separation can shrink between two samples of piece i (``gap`` = ½ makes
    the sampled constraint hold between samples to first order; 0 is eq. 8 as
    written). Arrays are (axis, samples, threats); v_pro's horizontal part is the
    release velocity's, so only its vertical part is a (samples, threats) array.
    """
    M, K1 = smp.W.shape
    L = threats.L
    shape = (M, K1)
    N = M * K1
    if L == 0:
        return Integrand(np.zeros(shape), [None, None, None], None)
    # samples are time-ordered: only a prefix can meet a threat still in flight
    tau = smp.tau.reshape(-1)
    S = int(np.searchsorted(tau, threats.horizon, side="right"))
    Pf, dPf, gp = np.zeros(N), np.zeros(N), np.zeros((N, 3))
    gvf = np.zeros((N, 3)) if w_v != 0.0 else None
    dPdT = None
    if S == 0:
        return Integrand(Pf.reshape(shape), [gp.reshape(shape + (3,)), None if gvf is None
                                             else gvf.reshape(shape + (3,)), None],
                         dPf.reshape(shape), None)
    g = threats.gravity
    theta = tau[:S, None] + threats.dt  # (S, L)
    V0 = threats.v0T  # (3, L)
    Vh = V0[:2]  # horizontal release velocity = horizontal v_pro
    # d = p_UAV − (p0 + v0 θ − ½ g θ² e_z), eq. 2 (threat.ballistic.predict) inlined;
    # (3, S) inputs made contiguous: broadcasting
    # strided views costs 4x
    xs = np.ascontiguousarray(smp.x[:2].reshape(2, -1, 3)[:, :S].transpose(0, 2, 1))
    d = xs[0][:, :, None] - threats.p0T[:, None, :]
    d -= V0[:, None, :] * theta
    d[2] += (0.5 * g) * (theta * theta)
    n = np.sqrt(np.einsum("ksl,ksl->sl", d, d))
    np.maximum(n, 1e-12, out=n)
    vpz = V0[2] - g * theta  # vertical v_pro(θ)
    dvp = d[0] * Vh[0]
    dvp += d[1] * Vh[1]
    dvp += d[2] * vpz  # d·v_pro
    Z = np.zeros((3, S, L))  # per-pair P, ∂P/∂t, ∂P/∂T_i: reduced over threats at once
    G = np.zeros((3, S))  # ∂P/∂p_UAV
    dead = theta > threats.Ts  # landed (θ > 0 for surviving threats)
    if w_d != 0.0:
        h = (threats.alpha * theta + threats.beta) * theta
        h += threats.gamma + threats.R_s
        h -= n
        if gap > 0.0:
            sp = np.sqrt(threats.vh2 + vpz * vpz)  # ‖v_pro(θ)‖
            step = np.repeat(smp.T / smp.K, K1)[:S, None]  # T_i / K of each sample
            h += (gap * step) * (sp + v_max)
        h[dead] = 0.0
        np.maximum(h, 0.0, out=h)  # eq. 8 hinge
        if h.any():
            rate = (2.0 * threats.alpha) * theta + threats.beta
            if gap > 0.0:
                rate -= ((gap * g) * step) * vpz / np.maximum(sp, 1e-12)
                np.multiply(h, sp + v_max, out=Z[2])
                Z[2] *= 2.0 * w_d * gap / smp.K
            np.multiply(h, h, out=Z[0])
            Z[0] *= w_d
            hn = h / n
            hn *= -2.0 * w_d
            G += np.einsum("sl,ksl->ks", hn, d)
            np.multiply(h, rate, out=Z[1])
            Z[1] *= 2.0 * w_d
            Z[1] -= hn * dvp
    if w_v != 0.0:
        vr = xs[1][:, :, None] - V0[:, None, :]
        vr[2] += g * theta  # v_rel = v_UAV − v_pro(θ)
        ine = n + eps
        np.divide(1.0, ine, out=ine)
        u = np.einsum("ksl,ksl->sl", vr, d)
        u *= ine  # eq. 10
        # fade w: 1 until T_s − taper, then C¹ down to 0 at landing (a hard cut would
        # make the cost jump as samples cross T_s)
        if float(tau[S - 1]) <= threats.first_landing - taper:
            wu = w_v * u  # every pair before its fade: w = 1
        else:
            xw = (threats.Ts - theta) * (1.0 / taper)
            np.clip(xw, 0.0, 1.0, out=xw)
            wu = (w_v * (3.0 - 2.0 * xw) * xw * xw) * u
            Z[1] += ((-6.0 * w_v / taper) * xw * (1.0 - xw)) * u * u  # ∂w/∂θ · u²
        Z[0] += wu * u
        tw = 2.0 * wu
        tw *= ine
        gvf[:S] = np.einsum("sl,ksl->sk", tw, d)
        # ∂u/∂d = (v_rel − u d/‖d‖)/(‖d‖+ε); ∂d/∂θ = −v_pro; ∂v_rel/∂θ = −a_pro = g e_z
        q = vr - (u / n) * d
        G += np.einsum("sl,ksl->ks", tw, q)
        qvp = q[0] * Vh[0]
        qvp += q[1] * Vh[1]
        qvp += q[2] * vpz
        Z[1] += tw * (g * d[2] - qvp)
    sums = Z.sum(2)
    Pf[:S], dPf[:S], gp[:S] = sums[0], sums[1], G.T
    if w_d != 0.0 and gap > 0.0:
        dPdT = np.zeros(N)
        dPdT[:S] = sums[2]
        dPdT = dPdT.reshape(shape)
    return Integrand(Pf.reshape(shape), [gp.reshape(shape + (3,)), None if gvf is None
                                         else gvf.reshape(shape + (3,)), None],
                     dPf.reshape(shape), dPdT)


# --- the terms as stand-alone costs (c, T) -> (J, ∂J/∂c, ∂J/∂T) --------------------
def cost_s(coeffs: np.ndarray, T: np.ndarray) -> Grad:
    """J_s: jerk energy ∫‖p⁽³⁾‖² dt."""
    return jerk_energy(coeffs, T)


def cost_t(coeffs: np.ndarray, T: np.ndarray) -> Grad:
    """J_t = Σ T_i."""
    return float(np.sum(T)), np.zeros_like(coeffs), np.ones_like(T)


def cost_f(coeffs: np.ndarray, T: np.ndarray, K: int, v_max: float, a_max: float,
           mu: float) -> Grad:
    """J_f: speed and acceleration violation, smoothed L1."""
    smp = sample(coeffs, T, K)
    return integrate(smp, feasibility_integrand(smp, v_max, a_max, mu))


def cost_o(coeffs: np.ndarray, T: np.ndarray, K: int, obstacles: Sequence[Obstacle],
           clearance: float, mu: float) -> Grad:
    """J_o: static obstacle clearance violation, smoothed L1."""
    smp = sample(coeffs, T, K)
    return integrate(smp, obstacle_integrand(smp, obstacles, clearance, mu))


def cost_d(coeffs: np.ndarray, T: np.ndarray, K: int, threats: ThreatSet, gap: float = 0.0,
           v_max: float = 0.0) -> Grad:
    """J_d (eq. 8), trajectory starting at the threats' planning time t_p; ``gap`` and
    ``v_max`` add the between-samples margin (see :func:`threat_integrand`)."""
    smp = sample(coeffs, T, K)
    return integrate(smp, threat_integrand(smp, threats, 1.0, 0.0, 0.0, gap=gap,
                                           v_max=v_max))


def cost_v(coeffs: np.ndarray, T: np.ndarray, K: int, threats: ThreatSet, eps: float,
           taper: float = 0.1) -> Grad:
    """J_v (eq. 10), trajectory starting at the threats' planning time t_p."""
    smp = sample(coeffs, T, K)
    return integrate(smp, threat_integrand(smp, threats, 0.0, 1.0, eps, taper))


#: Scalar smoothed L1 (see :func:`smoothed_l1`) of the duration bounds: the Python source
#: of the compiled kernel's ``_phi_div``, written once there.
_phi = kernels._phi_div.py_func


def cost_cover(coeffs: np.ndarray, T: np.ndarray, T_cover: float, T_max: float,
               mu: float) -> Grad:
    """J_c = φ_μ(T_cover − ΣT) + φ_μ(ΣT − T_max): the plan lasts until the threats have
    landed, and no longer than the horizon."""
    Tu = float(np.sum(T))
    f1, d1 = _phi(T_cover - Tu, mu)
    f2, d2 = _phi(Tu - T_max, mu)
    return f1 + f2, np.zeros_like(coeffs), np.full_like(T, d2 - d1)
