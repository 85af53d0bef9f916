"""The compiled kernels against independent computations: the UAD objective against its
numpy reference (1e-12 relative) on random problems, MINCO's banded LU against a dense
LAPACK solve, the BLAS-free small linear algebra against numpy / scipy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.signal import savgol_filter as scipy_savgol

from dodgelab import detlinalg
from dodgelab.config import PlanningConfig, ThreatConfig
from dodgelab.planning import kernels
from dodgelab.planning.costs import Box, Sphere
from dodgelab.planning.lbfgs import _two_loop
from dodgelab.planning.uad import UadObjective
from dodgelab.threat.ivory import ThreatSet, risk_of
from dodgelab.types import ReleaseCandidate

G = 9.81


def _threats(rng: np.random.Generator, L: int, t_p: float, spatial: bool = True) -> ThreatSet:
    cands = []
    for t_l in np.sort(rng.uniform(t_p - 0.3, t_p - 0.01, L)):
        p0 = np.array([4.0, 0.0, 1.6]) + rng.normal(0.0, 0.3, 3)
        tf = rng.uniform(0.5, 1.0)
        v0 = (rng.normal([0.0, 0.0, 1.5], 0.4) - p0 + 0.5 * np.array([0, 0, G]) * tf**2) / tf
        Ts = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * G * p0[2])) / G
        cands.append(ReleaseCandidate(float(t_l), p0, v0, float(Ts), float(t_l)))
    return ThreatSet.build(cands, t_p, ThreatConfig(), spatial=spatial)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


@pytest.mark.parametrize("seed", range(6))
def test_uad_eval_equals_the_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    M = int(rng.integers(1, 7))
    cfg = PlanningConfig(pieces=M, samples_per_piece=int(rng.integers(4, 20)),
                         sample_gap_factor=float(rng.choice([0.0, 0.5])),
                         w_v=float(rng.choice([0.0, 5.8])), w_d=float(rng.choice([0.0, 20.0])))
    ts = _threats(rng, int(rng.integers(0, 30)), 10.0, spatial=bool(seed % 2))
    ts = dataclasses.replace(ts, R_s=ts.R_s + 0.1)
    obstacles = [Sphere(rng.normal([1.0, 0.5, 1.5], 0.3), 0.4),
                 Box(np.array([-1.0, -0.5, 0.0]), np.array([-0.2, 0.4, 1.8]))][: seed % 3]
    head = np.stack([[0.0, 0.0, 1.5], rng.normal(0, 1.0, 3), rng.normal(0, 2.0, 3)])
    tail = np.stack([[0.3, 0.0, 1.5], np.zeros(3), np.zeros(3)])
    obj = UadObjective(head, tail, M, ts, cfg, obstacles, T_cover=float(rng.uniform(0, 2)),
                       T_max=float(rng.uniform(2, 5)))
    n_big = 0
    for _ in range(25):
        q = head[0] + rng.normal(0.0, 0.8, (M - 1, 3))
        x = obj.join(q, rng.uniform(0.05, 1.5, M))
        J, g = obj(x)
        Jr, gr = obj.reference(x)
        assert abs(J - Jr) <= 1e-12 * abs(Jr)
        assert _rel(g, gr) <= 1e-12
        n_big += Jr > 1e3
    assert n_big > 0  # the penalties were active somewhere, not only the smooth terms


def test_uad_eval_non_finite_input_gives_inf() -> None:
    ts = _threats(np.random.default_rng(0), 3, 10.0)
    obj = UadObjective(np.eye(3), np.eye(3), 3, ts, PlanningConfig(pieces=3), [], 1.0, 4.0)
    x = obj.join(np.zeros((2, 3)), np.ones(3))
    x[2] = np.nan
    J, g = obj(x)
    assert np.inf == J and not g.any()


@pytest.mark.parametrize("M", [1, 2, 5, 12])
def test_minco_band_lu_against_a_dense_lapack_solve(M: int) -> None:
    rng = np.random.default_rng(M)
    T = rng.uniform(0.05, 3.0, M)
    Tp = kernels.tpow(T)
    assert np.array_equal(Tp[:, 3], T * T * T)
    A = kernels.build_A(Tp)
    head, tail, q = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=(M - 1, 3))
    b = kernels.minco_rhs(head, tail, q)
    c, _, LU, piv, ok = kernels.minco_set(head, tail, q, T)
    assert ok
    ref = np.linalg.solve(A, b)
    assert _rel(c.reshape(-1, 3), ref) < 1e-10
    r = rng.normal(size=(6 * M, 3))
    assert _rel(kernels.lu_solve_T(LU, piv, r), np.linalg.solve(A.T, r)) < 1e-10


def test_two_loop_recursion_against_the_textbook_form() -> None:
    rng = np.random.default_rng(3)
    n, m = 9, 5
    S, Y = rng.normal(size=(m, n)), rng.normal(size=(m, n))
    Y += 3 * S  # positive curvature
    rho = 1.0 / np.einsum("ij,ij->i", S, Y)
    g = rng.normal(size=n)
    # H_k by the BFGS update formula, from H0 = (sᵀy/yᵀy) I of the newest pair
    H = np.eye(n) * (S[-1] @ Y[-1]) / (Y[-1] @ Y[-1])
    for s, y, r in zip(S, Y, rho, strict=True):
        V = np.eye(n) - r * np.outer(y, s)
        H = V.T @ H @ V + r * np.outer(s, s)
    assert _rel(_two_loop(g, S, Y, rho), -H @ g) < 1e-10


def test_risk_margin_against_a_direct_grid() -> None:
    rng = np.random.default_rng(5)
    ts = _threats(rng, 12, 10.0)
    plan = lambda t: np.stack([0.1 * (t - 10.0), np.zeros_like(t), 1.5 + 0 * t], -1)  # noqa: E731
    r = risk_of(ts, 0.01, plan=plan)
    horizon = float(np.max(ts.Ts - ts.dt))
    rel = np.linspace(0, horizon, max(2, int(np.ceil(horizon / 0.01)) + 1))
    th = rel[:, None] + ts.dt[None, :]
    pp = ts.p0[None] + ts.v0[None] * th[..., None]
    pp[..., 2] -= 0.5 * G * th**2
    m = np.linalg.norm(plan(10.0 + rel)[:, None] - pp, axis=-1) - (ts.radius(th) + ts.R_s)
    m[th > ts.Ts] = np.inf
    assert r.margin_m == pytest.approx(float(m.min()), abs=1e-12)
    assert r.at_risk == (m.min() < 0)


def test_small_linear_algebra_against_numpy() -> None:
    rng = np.random.default_rng(7)
    A = rng.normal(size=(7, 7))
    assert _rel(detlinalg.inv(A), np.linalg.inv(A)) < 1e-12
    with pytest.raises(detlinalg.SingularMatrixError):
        detlinalg.inv(np.ones((3, 3)) * [1.0, 2.0, 0.0])
    B = rng.normal(size=(4, 3, 7))
    assert _rel(detlinalg.matmul(B, A), np.einsum("abk,kj->abj", B, A)) < 1e-14
    assert detlinalg.dot([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == 32.0
    assert detlinalg.norm3([3.0, 4.0, 12.0]) == 13.0
    W = rng.normal(size=(6, 10))
    U, s, Vt = detlinalg.svd(W)
    s_ref = np.linalg.svd(W, compute_uv=False)
    assert _rel(s, s_ref) < 1e-13
    assert _rel(U @ np.diag(s) @ Vt, W) < 1e-13
    assert _rel(Vt @ Vt.T, np.eye(6)) < 1e-13


@pytest.mark.parametrize(("window", "order", "deriv"), [(5, 2, 0), (21, 3, 1), (21, 3, 2),
                                                       (9, 4, 3)])
def test_savgol_against_scipy(window: int, order: int, deriv: int) -> None:
    x = np.cumsum(np.random.default_rng(window).normal(size=(120, 3)), axis=0)
    ours = detlinalg.savgol_filter(x, window, order, deriv=deriv, delta=0.01, axis=0)
    ref = scipy_savgol(x, window, order, deriv=deriv, delta=0.01, axis=0)
    assert _rel(ours, ref) < 1e-11


def test_bench_figures_and_private_scratch() -> None:
    from dodgelab.bench import BenchContext
    from dodgelab.bench.uad import bench_minco_solve, bench_uad_eval

    a, b = BenchContext(quick=True), BenchContext(quick=True)
    assert a.scratch != b.scratch and a.scratch.is_dir() and b.scratch.is_dir()
    ev = bench_uad_eval(a)
    assert ev["us_per_eval"] > 0 and ev["numpy_us_per_eval"] > 0 and ev["n"] == 200
    mi = bench_minco_solve(a)
    assert mi["us_set"] > 0 and mi["us_propagate"] > 0


def test_quaternions_against_scipy_rotation() -> None:
    from scipy.spatial.transform import Rotation

    from dodgelab.quaternion import quat_to_matrix, slerp

    rng = np.random.default_rng(11)
    q = rng.normal(size=(40, 4))
    assert _rel(quat_to_matrix(q), Rotation.from_quat(q).as_matrix()) < 1e-14
    q0 = q / np.linalg.norm(q, axis=1, keepdims=True)
    q1 = q0 + rng.normal(scale=0.4, size=q0.shape)
    q1 /= np.linalg.norm(q1, axis=1, keepdims=True)
    q1[::3] *= -1  # the other hemisphere: the shortest arc is taken
    q1[1] = q0[1]  # no rotation at all
    w = rng.uniform(size=len(q0))
    q1s = np.where(np.sum(q0 * q1, 1)[:, None] < 0, -q1, q1)
    r0 = Rotation.from_quat(q0)
    ref = (r0 * Rotation.from_rotvec((r0.inv() * Rotation.from_quat(q1s)).as_rotvec()
                                     * w[:, None])).as_quat()
    assert _rel(slerp(q0, q1, w), ref) < 1e-14


def test_landed_and_malformed_candidates_do_not_change_the_threat_set() -> None:
    from dodgelab.threat.ivory import surviving

    rng = np.random.default_rng(2)
    ts = _threats(rng, 6, 10.0)
    live = [ReleaseCandidate(float(10.0 - d), p, v, float(s), 9.9)
            for d, p, v, s in zip(ts.dt, ts.p0, ts.v0, ts.Ts, strict=True)]
    landed = [ReleaseCandidate(float(t), np.zeros(3), np.ones(3), 0.5, float(t))
              for t in np.linspace(0.0, 9.0, 500)]
    bad = [ReleaseCandidate(9.95, np.array([np.nan, 0, 0]), np.ones(3), 1.0, 9.95),
           ReleaseCandidate(None, np.zeros(3), np.ones(3), 1.0, 9.9)]  # type: ignore[arg-type]
    mixed = landed[:250] + live[:3] + bad + landed[250:] + live[3:]
    assert surviving(mixed, 10.0) == live
    a = ThreatSet.build(live, 10.0, ThreatConfig())
    b = ThreatSet.build(mixed, 10.0, ThreatConfig())
    for f in ("dt", "p0", "v0", "Ts"):
        assert np.array_equal(getattr(a, f), getattr(b, f))


def _same_result(a, b) -> None:  # noqa: ANN001 - two LbfgsResult
    assert (a.n_iter, a.n_evals, a.status) == (b.n_iter, b.n_evals, b.status)
    assert a.f == b.f or (np.isnan(a.f) and np.isnan(b.f))
    assert a.x.tobytes() == b.x.tobytes()
    assert a.g.tobytes() == b.g.tobytes()
    assert (a.memory is None) == (b.memory is None)
    if a.memory is not None:
        assert len(a.memory.S) == len(b.memory.S)
        for sa, sb, ya, yb in zip(a.memory.S, b.memory.S, a.memory.Y, b.memory.Y, strict=True):
            assert sa.tobytes() == sb.tobytes() and ya.tobytes() == yb.tobytes()


@pytest.mark.parametrize("seed", range(8))
def test_compiled_lbfgs_equals_the_python_loop_bit_for_bit(seed: int) -> None:
    """``UadObjective.minimize`` (L-BFGS and line search compiled around the kernel) against
    ``lbfgs.minimize`` calling the same kernel from Python: same iterates, evaluations,
    status and memory to the last bit, cold and warm (seeded memory), bisection and
    interpolation, short and long memories, capped and converged solves."""
    from dodgelab.planning.lbfgs import LbfgsParams, minimize

    rng = np.random.default_rng(100 + seed)
    M = int(rng.integers(1, 7))
    cfg = PlanningConfig(pieces=M)
    ts = _threats(rng, int(rng.integers(1, 40)), 10.0, spatial=bool(seed % 2))
    ts = dataclasses.replace(ts, R_s=ts.R_s + 0.1)
    obstacles = [Sphere(rng.normal([1.0, 0.5, 1.5], 0.3), 0.4)][: seed % 2]
    head = np.stack([[0.0, 0.0, 1.5], rng.normal(0, 1.0, 3), rng.normal(0, 2.0, 3)])
    tail = np.stack([[0.3, 0.0, 1.5], np.zeros(3), np.zeros(3)])
    obj = UadObjective(head, tail, M, ts, cfg, obstacles, T_cover=float(rng.uniform(0, 2)),
                       T_max=float(rng.uniform(2, 5)))
    x0 = obj.join(head[0] + rng.normal(0.0, 0.8, (M - 1, 3)), rng.uniform(0.05, 1.5, M))
    p = LbfgsParams(mem_size=int(rng.choice([1, 3, 16])), past=int(rng.choice([0, 3])),
                    max_iterations=int(rng.choice([0, 5, 40])), interpolate=bool(seed % 3 == 0),
                    g_epsilon=float(rng.choice([0.0, 1e-3])))
    ref = minimize(obj, x0, p)
    n0 = obj.n_evals
    got = obj.minimize(x0, p)
    assert obj.n_evals - n0 == got.n_evals
    _same_result(got, ref)
    assert ref.n_evals > 1
    # the caller's evaluation at x0 is not repeated inside, but counted as the
    # optimiser's: the same result and count, the caller's own evaluation on top
    n0 = obj.n_evals
    f0, g0 = obj(x0)
    _same_result(obj.minimize(x0, p, start=(f0, g0)), ref)
    assert obj.n_evals - n0 == 1 + ref.n_evals
    # warm: seeded with the memory of the first solve, from a perturbed point
    x1 = ref.x + rng.normal(0.0, 0.05, ref.x.shape)
    _same_result(obj.minimize(x1, p, ref.memory), minimize(obj, x1, p, ref.memory))
    # a non-finite start
    bad = x0.copy()
    bad[-1] = np.nan
    _same_result(obj.minimize(bad, p), minimize(obj, bad, p))


def test_escape_margins_against_numpy_brute_force() -> None:
    """min over (time, threat) of ‖p0 + D n − p_pro‖ − radius, against numpy elementwise
    arithmetic in the same operation order (so equal to the bit)."""
    rng = np.random.default_rng(7)
    pp = rng.normal(0.0, 2.0, (3, 24, 13))
    rad = rng.uniform(0.0, 1.5, (24, 13))
    p0 = rng.normal(0.0, 1.0, 3)
    dirs = rng.normal(0.0, 1.0, (8, 3))
    D = np.linspace(0.25, 3.0, 12)
    got = kernels.escape_margins(p0, dirs, D, pp, rad)
    e = p0[None, None, :] + D[None, :, None] * dirs[:, None, :]  # (8, 12, 3)
    r = [e[..., k, None, None] - pp[k][None, None] for k in range(3)]  # (8, 12, 24, 13)
    want = np.min(np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) - rad, axis=(2, 3))
    assert got.shape == (8, 12)
    assert got.tobytes() == want.tobytes()


def _escape_reference(p0, pp, vp, rad, theta, dt, min_height, escape_margin):  # noqa: ANN001, ANN202
    """The escape-point choice written with numpy (what ``escape_choice`` replaced)."""
    from dodgelab.detlinalg import norm3

    d = p0[:, None, None] - pp
    margin = np.sqrt(np.einsum("knl,knl->nl", d, d)) - rad
    i, l = np.unravel_index(int(np.argmin(margin)), margin.shape)
    t_arr = float(theta[i, l] - dt[l])
    vhat = vp[:, i, l] / max(norm3(vp[:, i, l]), 1e-9)
    side = np.array([-vhat[1], vhat[0], 0.0])
    if norm3(side) < 1e-6:
        side = np.array([1.0, 0.0, 0.0])
    side /= norm3(side)
    up = np.array([vhat[1] * side[2] - vhat[2] * side[1], vhat[2] * side[0] - vhat[0] * side[2],
                   vhat[0] * side[1] - vhat[1] * side[0]])
    ang = np.arange(8) * (np.pi / 4)
    dirs = np.cos(ang)[:, None] * side + np.sin(ang)[:, None] * up
    D = np.linspace(0.25, 3.0, 12)
    pts = p0 + dirs[:, None, :] * D[None, :, None]
    marg = kernels.escape_margins(p0, np.ascontiguousarray(dirs), D, pp, rad)
    marg[pts[..., 2] < min_height] = -np.inf
    clear = marg >= escape_margin
    first = np.where(clear.any(1), clear.argmax(1), len(D) - 1)
    order = np.lexsort((-marg[np.arange(8), first], np.where(clear.any(1), first, 99)))
    return order, first, pts, t_arr


@pytest.mark.parametrize("seed", range(12))
def test_escape_choice_equals_the_numpy_reference(seed: int) -> None:
    """Same order, first clear distances, points and time to the bit; some cases with
    every direction blocked, ties of the sort keys, a vertical threat velocity."""
    from dodgelab.planning.uad import _ESC_COS, _ESC_D, _ESC_S, _ESC_SIN

    rng = np.random.default_rng(300 + seed)
    ts = _threats(rng, int(rng.integers(1, 50)), 10.0, spatial=bool(seed % 2))
    theta = _ESC_S[:, None] * (ts.Ts - ts.dt)[None, :] + ts.dt[None, :]
    pp, vp = ts.state(theta)
    if seed == 3:
        vp[:2] = 0.0  # straight down: the side vector degenerates
    rad = ts.radius(theta) + ts.R_s
    p0 = rng.normal([0.0, 0.0, 1.5], 1.0 if seed % 3 else 0.05)
    min_h, esc = float(rng.choice([0.3, 1.4])), float(rng.choice([0.1, 0.5, 5.0]))
    want = _escape_reference(p0, pp, vp, rad, theta, ts.dt, min_h, esc)
    got = kernels.escape_choice(p0, pp, vp, np.ascontiguousarray(rad), theta, ts.dt,
                                _ESC_COS, _ESC_SIN, _ESC_D, min_h, esc)
    assert got[0].tolist() == want[0].tolist()
    assert got[1].tolist() == want[1].tolist()
    assert got[2].tobytes() == want[2].tobytes()
    assert got[3] == want[3]


def test_escape_direction_table_is_cos_sin_of_its_angles() -> None:
    """The escape directions are written out (no CPU-dispatched np.cos/np.sin on the
    replay path); they must be the correctly rounded cos/sin of the grid's float angles."""
    import math

    from dodgelab.planning import uad

    assert len(uad._ESC_ANG) == len(uad._ESC_COS) == len(uad._ESC_SIN) == 8
    for a, c, s in zip(uad._ESC_ANG, uad._ESC_COS, uad._ESC_SIN, strict=True):
        assert float(c) == math.cos(float(a))
        assert float(s) == math.sin(float(a))


@pytest.mark.parametrize("seed", range(4))
def test_escape_grid_equals_the_threat_set_bit_for_bit(seed: int) -> None:
    """The escape guesses' compiled grid: θ, eq. 2's position and velocity and R + R_s as
    ``ThreatSet.state`` / ``ThreatSet.radius`` compute them, to the bit."""
    from dodgelab.planning.uad import _ESC_S

    rng = np.random.default_rng(500 + seed)
    ts = _threats(rng, int(rng.integers(1, 50)), 10.0, spatial=bool(seed % 2))
    theta = _ESC_S[:, None] * (ts.Ts - ts.dt)[None, :] + ts.dt[None, :]
    pp, vp = ts.state(theta)
    rad = ts.radius(theta) + ts.R_s
    got = kernels.escape_grid(_ESC_S, ts.p0, ts.v0, ts.dt, ts.Ts,
                              np.array([ts.alpha, ts.beta, ts.gamma, ts.R_s, ts.gravity]))
    for g, w in zip(got, (theta, pp, vp, rad), strict=True):
        assert g.shape == w.shape
        assert g.tobytes() == w.tobytes()
