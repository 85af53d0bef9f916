"""The compiled UAD kernels' results pinned to the bit.

The digests below were computed with the kernels as they were before their speed work
(the vectorised threat loop, the three-column MINCO solves, the shared sampling rows, the
reused start evaluation): that work had to do the same arithmetic in the same order, so
these bits must not move. ``test_compiled.py`` checks the kernels against independent
numpy code to 1e-12 and the compiled L-BFGS against the Python one bit for bit; this
file catches a change that keeps both but moves the last bits, which the optimiser would
amplify into other plans (and another committed report). Update a digest only in a
commit that says why the arithmetic changed.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from dodgelab.planning import kernels

G = 9.81


def _problem(seed: int) -> tuple[np.ndarray, ...]:
    """Raw kernel inputs (no config defaults involved): ends, thr, obstacles, params."""
    rng = np.random.default_rng(9000 + seed)
    M = int(rng.integers(1, 7))
    K = int(rng.integers(4, 20))
    L = int(rng.integers(0, 41)) if seed % 4 else 40
    thr = np.empty((8, L))
    for l in range(L):
        p0 = np.array([4.0, 0.0, 1.6]) + rng.normal(0.0, 0.3, 3)
        tf = rng.uniform(0.5, 1.0)
        v0 = (rng.normal([0.0, 0.0, 1.5], 0.4) - p0 + 0.5 * np.array([0, 0, G]) * tf**2) / tf
        Ts = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * G * p0[2])) / G
        thr[0, l] = rng.uniform(0.01, 0.3)
        thr[1:4, l] = p0
        thr[4:7, l] = v0
        thr[7, l] = Ts
    obstacles = np.array([[0.0, *rng.normal([1.0, 0.5, 1.5], 0.3), 0.4, 0.0, 0.0],
                          [1.0, -1.0, -0.5, 0.0, -0.2, 0.4, 1.8]])[: seed % 3]
    head = np.stack([[0.0, 0.0, 1.5], rng.normal(0, 1.0, 3), rng.normal(0, 2.0, 3)])
    tail = np.stack([[0.3, 0.0, 1.5], np.zeros(3), np.zeros(3)])
    spatial = bool(seed % 2)
    values = dict(w_s=10.0, w_t=0.5, w_f_chi_f=1e5, w_o_chi_o=1e5,
                  w_d_chi_d=float(rng.choice([0.0, 2e7])) if seed > 1 else 2e7,
                  w_v_chi_v=float(rng.choice([0.0, 5.8])) if seed > 1 else 5.8,
                  epsilon=1e-3, gap=float(rng.choice([0.0, 0.5])) if seed > 1 else 0.5,
                  v_max=3.0, a_max=8.0, mu=0.01, taper=0.1, clearance=0.3,
                  T_cover=float(rng.uniform(0.0, 2.0)), T_max=float(rng.uniform(2.0, 5.0)),
                  K=float(K), alpha=0.5 if spatial else 0.0, beta=2.0 if spatial else 0.0,
                  gamma=0.1 if spatial else 0.0, R_s=0.4, gravity=G)
    params = np.array([values[k] for k in kernels.PARAMS])
    xs = []
    for _ in range(12):
        q = head[0] + rng.normal(0.0, 0.8, (M - 1, 3))
        T = rng.uniform(0.05, 1.5, M)
        tau = np.where(T > 1.0, np.sqrt(np.maximum(2.0 * T - 1.0, 0.0)) - 1.0,
                       1.0 - np.sqrt(np.maximum(2.0 / T - 1.0, 0.0)))
        xs.append(np.concatenate([q.ravel(), tau]))
    return np.stack([head, tail]), np.ascontiguousarray(thr), np.ascontiguousarray(
        obstacles).reshape(-1, 7), params, np.array(xs)


# L-BFGS settings in kernels.LBFGS_PARAMS order: past 3, delta 1e-5, no gradient test,
# 40 iterations, 64 line-search steps, GCOPTER's step bounds and Wolfe constants
_LP = np.array([3.0, 1e-5, 0.0, 40.0, 64.0, 1e-32, 1e20, 1e-4, 0.9, 1e-6, 1e-16, 0.0])


def _digests(seed: int) -> tuple[str, str]:
    ends, thr, obstacles, params, xs = _problem(seed)
    h = hashlib.sha256()
    for x in xs:
        J, g = kernels.uad_eval(np.ascontiguousarray(x), ends, thr, obstacles, params)
        h.update(np.float64(J).tobytes())
        h.update(np.asarray(g).tobytes())
    n = xs.shape[1]
    lp = _LP.copy()
    lp[11] = float(seed % 2)  # bisection and interpolation
    x0 = np.ascontiguousarray(xs[0])
    out = kernels.uad_lbfgs(x0, ends, thr, obstacles, params, np.zeros((0, n)),
                            np.zeros((0, n)), 16, lp, 0.0, np.zeros(0))
    xo, f, g, it, ev, st, S, Y, k = out
    hl = hashlib.sha256()
    for a in (xo, np.float64(f), g, np.array([it, ev, st, k], dtype=np.int64)):
        hl.update(np.asarray(a).tobytes())
    for i in range(max(k, 0)):
        hl.update(S[i].tobytes())
        hl.update(Y[i].tobytes())
    return h.hexdigest()[:24], hl.hexdigest()[:24]


PINNED = {
    0: ('8845f730d402edfa34ab751a', '7b004f63a2a4588fecff433a'),
    1: ('bec691a9c0f3d7f03e7f7335', '08a040d161b154734d9d5a93'),
    2: ('21df1c7425fa8291918541ea', '88d696823651eea29dd7459e'),
    3: ('c48bd27358e67639eb61ff73', 'c6272d8ccc214f9075c68d1b'),
    4: ('f9963e3747d8ec1519ce65b2', '87ae98e1fbd20454356fd3f1'),
    5: ('dbabecf6b871e69ce36a6674', '6926a0b49355c47df22dd815'),
    6: ('15ee7d005fc228a25fa59eef', 'd9354742621ba7dc79213836'),
    7: ('71d8f0c35419b4795c8d55b7', '3620e9a6894eb6cc3bda4d43'),
    8: ('ea91ccd7f9076f937fd5cfe7', '7c079349a8ab2441ef4d3c17'),
    9: ('4b5fd87b4c7a5ca98c01757d', '9c84581997258a8d9d9585a9'),
}


@pytest.mark.parametrize("seed", sorted(PINNED))
def test_uad_kernels_give_the_pinned_bits(seed: int) -> None:
    assert _digests(seed) == PINNED[seed]
