"""Rendering and sensor models against independent computations."""

from __future__ import annotations

import numpy as np

from dodgelab.synth import sensors as S  # noqa: N812
from dodgelab.synth.render import Prims, Raster, render

FX, FY, CX, CY = 380.0, 380.0, 320.0, 240.0


def _sdf_march(d: np.ndarray, sdf, z_max: float = 30.0) -> float:
    """Independent ray-primitive distance: sphere tracing of a signed distance function."""
    u = d / np.linalg.norm(d)
    s = 0.0
    for _ in range(2000):
        dist = sdf(s * u)
        if dist < 1e-7:
            return s * u[2]  # optical z
        s += dist
        if s > z_max:
            break
    return np.inf


def _scene() -> tuple[Prims, list]:
    sph = (np.array([-0.5, 0.0, 3.0]), 0.3)
    cap = (np.array([0.3, -0.6, 3.5]), np.array([0.6, 0.5, 4.0]), 0.12)
    box = (np.array([1.2, 0.3, 5.0]), np.array([0.3, 0.4, 0.2]), 0.4)
    c, s_ = np.cos(box[2]), np.sin(box[2])
    Rb = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    plane = (np.array([0.0, 0.0, -1.0]), 7.0)  # z = 7 wall
    prims = Prims([(sph[0], sph[1], 2)], [(cap[0], cap[1], cap[2], 3)],
                  [(box[0], box[1], Rb, 4)], [(plane[0], plane[1], 0)])

    def sdf_s(p: np.ndarray) -> float:
        return np.linalg.norm(p - sph[0]) - sph[1]

    def sdf_c(p: np.ndarray) -> float:
        a, b, r = cap
        h = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        return np.linalg.norm(p - a - h * (b - a)) - r

    def sdf_b(p: np.ndarray) -> float:
        q = np.abs(Rb.T @ (p - box[0])) - box[1]
        return np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0)

    def sdf_p(p: np.ndarray) -> float:
        return 7.0 - p[2]

    return prims, [sdf_s, sdf_c, sdf_b, sdf_p]


def test_depth_equals_ray_primitive_distance() -> None:
    r = Raster(640, 480, FX, FY, CX, CY)
    prims, sdfs = _scene()
    z, ids, _ = render(r, prims)
    rng = np.random.default_rng(0)
    checked = {0: 0, 2: 0, 3: 0, 4: 0}
    for _ in range(400):
        u, v = int(rng.integers(0, 640)), int(rng.integers(0, 480))
        d = np.array([(u - CX) / FX, (v - CY) / FY, 1.0])
        zt = min(_sdf_march(d, f) for f in sdfs)
        if np.isfinite(zt):
            assert abs(z[v, u] - zt) < 2e-4, (u, v, z[v, u], zt, ids[v, u])
            checked[int(ids[v, u])] += 1
    # a pixel on each primitive centre
    for c, pid in ((np.array([-0.5, 0.0, 3.0]), 2), (np.array([0.45, -0.05, 3.75]), 3),
                   (np.array([1.2, 0.3, 5.0]), 4)):
        u, v = int(FX * c[0] / c[2] + CX), int(FY * c[1] / c[2] + CY)
        d = np.array([(u - CX) / FX, (v - CY) / FY, 1.0])
        assert ids[v, u] == pid
        assert abs(z[v, u] - min(_sdf_march(d, f) for f in sdfs)) < 2e-4
    assert checked[0] > 100


def test_noise_free_depth_is_exact_and_noise_follows_the_model() -> None:
    m = S.DepthModel(f=FX, baseline=0.095, subpixel=0.08, steps=32, cell=16)
    z = np.full((480, 640), 3.0, np.float32)
    ids = np.zeros((480, 640), np.int16)
    dark = np.zeros((480, 640), bool)
    exact = S.depth_sensor(z, ids, dark, m, np.random.default_rng(0), noise=False)
    assert (exact == 3000).all()
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(30):
        d = S.depth_sensor(z, ids, dark, m, rng).astype(float)
        ok = d > 0
        errs.append(d[ok] / 1000.0 - 3.0)
        # left invalid band: u < f B / Z
        assert not ok[:, : int(FX * 0.095 / 3.0) - 1].any()
    e = np.concatenate(errs)
    sig = float(m.sigma_z(np.array(3.0)))  # ~1.9 cm at 3 m
    step = 3.0**2 / (FX * 0.095) / 32
    expected = np.sqrt(sig**2 + step**2 / 12 + 0.001**2 / 12)
    assert abs(e.std() / expected - 1.0) < 0.15, (e.std(), expected)
    assert abs(e.mean()) < 0.2 * sig
    # spatially correlated: neighbours agree far more than white noise would
    d = S.depth_sensor(z, ids, dark, m, np.random.default_rng(2)).astype(float)
    a, b = d[100:400, 200:600], d[100:400, 201:601]
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.6  # white noise: ~0


def test_range_limits_and_occlusion_shadow() -> None:
    m = S.DepthModel(f=FX)
    z = np.full((480, 640), 6.0, np.float32)
    z[:, 300:340] = 1.0  # a pole in front of a far wall
    z[:10] = 12.0  # beyond range
    z[10:20] = 0.3  # below min-Z
    ids = np.zeros(z.shape, np.int16)
    d = S.depth_sensor(z, ids, np.zeros(z.shape, bool), m, np.random.default_rng(0), noise=False)
    assert (d[:20] == 0).all()
    d = S.depth_sensor(z, ids, np.zeros(z.shape, bool), m, np.random.default_rng(0))
    shadow = int(FX * 0.095 * (1 / 1.0 - 1 / 6.0))  # ~30 px left of the pole
    row = d[240]
    assert (row[300 - shadow + 3: 298] == 0).all()
    assert (row[250: 300 - shadow - 3] > 0).mean() > 0.9


def test_detector_jitter_matches_its_model() -> None:
    m = S.DetectorModel(jitter_px=1.0, jitter_px_per_m=0.3, miss_rate=0.0, swap_rate=0.0)
    rng = np.random.default_rng(0)
    Pc = np.column_stack([np.linspace(-0.3, 0.3, 17), np.linspace(-0.8, 0.8, 17), np.full(17, 4.0)])
    uv = np.column_stack([FX * Pc[:, 0] / 4 + CX, FY * Pc[:, 1] / 4 + CY])
    zbuf = np.full((480, 640), np.inf, np.float32)
    res = []
    for _ in range(400):
        out, score, found, _ = S.detect(Pc, uv, zbuf, m, rng)
        assert found and (score > 0.5).all()
        res.append(out - uv)
    r = np.concatenate(res)
    assert abs(r.std() / (1.0 + 0.3 * 4.0) - 1) < 0.1
    # occluded joints (z-buffer in front) get low scores
    zb = np.full((480, 640), 2.0, np.float32)
    _, score, _, _ = S.detect(Pc, uv, zb, m, rng)
    assert (score < 0.4).all()
