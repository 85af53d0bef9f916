"""Rendering and sensor models against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_detector_error_matches_the_coco_model() -> None:
    """Per-axis error oks_scale * sigma_j * s (COCO sigmas, object scale s); a smear of
    |v| T px along the image velocity adds a uniform spread of that length and lowers the
    score by 1 / (1 + (smear / blur_score_px)^2)."""
    m = S.DetectorModel(oks_scale=1.0, miss_rate=0.0, swap_rate=0.0)
    rng = np.random.default_rng(0)
    Pc = np.column_stack([np.linspace(-0.3, 0.3, 17), np.linspace(-0.8, 0.8, 17), np.full(17, 4.0)])
    uv = np.column_stack([FX * Pc[:, 0] / 4 + CX, FY * Pc[:, 1] / 4 + CY])
    zbuf = np.full((480, 640), np.inf, np.float32)
    # object scale: joints span 1.6 m at 4 m -> h = 1.15 * 1.6 * FY / 4, w = 0.35 h
    h = 1.15 * 1.6 * FY / 4
    s_ref = np.sqrt(0.5 * h * 0.35 * h)
    assert S.object_scale(uv) == pytest.approx(s_ref, rel=1e-3)
    res = []
    for _ in range(600):
        out, score, found, _ = S.detect(Pc, uv, zbuf, m, rng)
        assert found and (score > 0.5).all()
        res.append(out - uv)
    r = np.array(res)  # (600, 17, 2)
    ratio = r.std(axis=0) / (S.COCO_SIGMAS * s_ref)[:, None]
    assert np.all(np.abs(ratio - 1) < 0.12), ratio
    assert m.mean_oks() == pytest.approx(0.8)
    # blur: 600 px/s along u over 20 ms = a 12 px smear on every joint
    vel = np.tile([600.0, 0.0], (17, 1))
    m0 = S.DetectorModel(oks_scale=1e-6, miss_rate=0.0, swap_rate=0.0, blur_score_px=12.0)
    res, sc = [], []
    for _ in range(600):
        out, score, _, _ = S.detect(Pc, uv, zbuf, m0, rng, uv_vel=vel, exposure_s=0.02)
        res.append(out - uv)
        sc.append(score)
    r = np.array(res)
    assert np.abs(r[..., 1]).max() < 1e-3  # nothing across the motion
    assert r[..., 0].min() >= -6.0 - 1e-6 and r[..., 0].max() <= 6.0 + 1e-6
    assert r[..., 0].std() == pytest.approx(12.0 / np.sqrt(12), rel=0.05)
    _, s_sharp, _, _ = S.detect(Pc, uv, zbuf, m0, np.random.default_rng(1))
    np.testing.assert_allclose(np.array(sc).mean(0), 0.5 * (s_sharp + 0.0), atol=0.03)
    # occluded joints (z-buffer in front) get low scores
    zb = np.full((480, 640), 2.0, np.float32)
    _, score, _, _ = S.detect(Pc, uv, zb, m, rng)
    assert (score < 0.4).all()


def test_a_wrist_hidden_by_its_hand_scores_below_the_keypoint_cut() -> None:
    """The z-buffer hides a wrist when its hand lies 10 cm nearer the camera at its pixel
    (beyond the wrist's 8 cm tolerance); a hidden joint scores uniformly in the synth
    config's ``keypoint_occluded_score``, below PAPT's ``keypoint_min_score``, so PAPT
    drops it. The wrist's own surface 3 cm nearer than its centre leaves it visible."""
    from dodgelab.config import Config

    cfg = Config()
    lo, hi = cfg.synth.keypoint_occluded_score
    m = S.DetectorModel(oks_scale=1e-6, miss_rate=0.0, swap_rate=0.0,
                        occluded_score=(lo, hi))
    Pc = np.column_stack([np.linspace(-0.3, 0.3, 17), np.linspace(-0.8, 0.8, 17), np.full(17, 3.0)])
    uv = np.column_stack([FX * Pc[:, 0] / 3 + CX, FY * Pc[:, 1] / 3 + CY])
    rw = 10  # right_wrist
    u, v = int(uv[rw, 0]), int(uv[rw, 1])
    hand = np.full((480, 640), np.inf, np.float32)
    hand[v - 3:v + 4, u - 3:u + 4] = 3.0 - 0.10
    skin = hand.copy()
    skin[v - 3:v + 4, u - 3:u + 4] = 3.0 - 0.03
    rng = np.random.default_rng(5)
    hidden = np.array([S.detect(Pc, uv, hand, m, rng)[1][rw] for _ in range(2000)])
    shown = np.array([S.detect(Pc, uv, skin, m, rng)[1][rw] for _ in range(200)])
    assert hidden.max() < cfg.perception.keypoint_min_score
    assert hidden.min() >= lo - 1e-6
    # uniform on [lo, hi): mean (lo + hi) / 2, SD (hi - lo) / sqrt(12)
    assert hidden.mean() == pytest.approx((lo + hi) / 2, abs=0.01)
    assert hidden.std() == pytest.approx((hi - lo) / np.sqrt(12), rel=0.06)
    assert shown.min() > cfg.perception.keypoint_min_score


def test_stereo_noise_static_share_is_the_frame_to_frame_correlation() -> None:
    """Two frames' noise fields share the frozen grid: per cell, their correlation is the
    static share f and each field keeps unit variance (scaled by 3/2 before the bilinear
    upsampling, so the coarse values are 1.5 * N(0, 1))."""
    rng = np.random.default_rng(3)
    h, w, cell = 480, 640, 16
    static = S.static_grid(np.random.default_rng(4), h, w, cell)
    assert static.shape == (h // cell, w // cell)
    for f in (0.0, 0.5, 0.9):
        a = S.correlated_field(rng, h, w, cell, 1.0, static, f)
        b = S.correlated_field(rng, h, w, cell, 1.0, static, f)
        # the coarse values sit at the cell centres of the upsampled field (INTER_LINEAR
        # maps output pixel centre (x + 0.5) / cell - 0.5 to the coarse grid)
        ca = a[cell // 2::cell, cell // 2::cell] / 1.5
        cb = b[cell // 2::cell, cell // 2::cell] / 1.5
        n = ca.size  # 1200 cells: the SE of a correlation is ~ (1 - r^2) / sqrt(n)
        assert np.corrcoef(ca.ravel(), cb.ravel())[0, 1] == pytest.approx(f, abs=4 / np.sqrt(n))
        assert ca.std() == pytest.approx(1.0, rel=0.08)


def test_correlated_detector_error_is_ar1_with_the_same_marginals() -> None:
    """With ``error_corr_s = tau`` the per-joint error is AR(1): lag-1 correlation
    exp(-dt / tau), lag-k exp(-k dt / tau), the same per-axis SD as the fresh model; the
    place along the blur smear keeps its uniform marginal (SD L / sqrt(12)) and is
    correlated from frame to frame. Without a state the draw is the fresh model's."""
    tau, dt = 0.3, 1 / 30
    m = S.DetectorModel(oks_scale=1.0, miss_rate=0.0, swap_rate=0.0, error_corr_s=tau,
                        frame_dt_s=dt)
    assert m.rho() == pytest.approx(np.exp(-dt / tau))
    Pc = np.column_stack([np.linspace(-0.3, 0.3, 17), np.linspace(-0.8, 0.8, 17), np.full(17, 4.0)])
    uv = np.column_stack([FX * Pc[:, 0] / 4 + CX, FY * Pc[:, 1] / 4 + CY])
    zbuf = np.full((480, 640), np.inf, np.float32)
    s_ref = S.object_scale(uv)
    rng, state = np.random.default_rng(8), {}
    r = np.array([S.detect(Pc, uv, zbuf, m, rng, state=state)[0] - uv for _ in range(6000)])
    e = r / (S.COCO_SIGMAS * s_ref)[None, :, None]  # standardised, (T, 17, 2)
    x = e.reshape(len(e), -1)
    x = x - x.mean(0)
    for k in (1, 5):
        rk = (x[k:] * x[:-k]).mean() / (x * x).mean()
        assert rk == pytest.approx(np.exp(-k * dt / tau), abs=0.03)
    assert np.sqrt((x * x).mean()) == pytest.approx(1.0, rel=0.08)  # AR(1) SE is larger
    # blur: 600 px/s over 20 ms = a 12 px smear, uniform marginal, correlated in time
    m0 = S.DetectorModel(oks_scale=1e-6, miss_rate=0.0, swap_rate=0.0, error_corr_s=tau,
                         frame_dt_s=dt)
    vel = np.tile([600.0, 0.0], (17, 1))
    st: dict = {}
    a = np.array([S.detect(Pc, uv, zbuf, m0, rng, uv_vel=vel, exposure_s=0.02, state=st)[0][:, 0]
                  - uv[:, 0] for _ in range(6000)])
    assert a.min() >= -6.0 - 1e-6 and a.max() <= 6.0 + 1e-6
    assert a.std() == pytest.approx(12.0 / np.sqrt(12), rel=0.08)
    hist = np.histogram(a.ravel(), bins=6, range=(-6, 6))[0] / a.size
    np.testing.assert_allclose(hist, 1 / 6, atol=0.03)
    ac = a - a.mean(0)
    assert (ac[1:] * ac[:-1]).mean() / (ac * ac).mean() > 0.8
    # no state: the fresh model, draw for draw
    m_fresh = S.DetectorModel(oks_scale=1.0, miss_rate=0.0, swap_rate=0.0)
    out1 = S.detect(Pc, uv, zbuf, m, np.random.default_rng(2))[0]
    out2 = S.detect(Pc, uv, zbuf, m_fresh, np.random.default_rng(2))[0]
    np.testing.assert_array_equal(out1, out2)
