"""3D-SORT of the Lu et al. 2022 baseline against hand computations.

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. Hand computations: the published 13-state CA filter written out entry by
entry, one predict + update in plain matrix algebra; the association cost of a
constructed two-track case; the fixed-gravity ballistic fit on a noiseless track.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dodgelab.config import BaselineConfig
from dodgelab.perception.ball import (
    BallPerception,
    CaKalman,
    Sort3D,
    ballistic_fit,
    fit_sigma,
    predict_as_coded,
    predict_idealised,
)
from dodgelab.perception.ball_detector import BallBox
from dodgelab.types import CameraModel, RgbdFrame

CAM = CameraModel(640, 480, np.array([[380.0, 0, 320.0], [0, 380.0, 240.0], [0, 0, 1]]))
#: The public code's tracker exactly: association by 1 - cost >= 0.15, P0 = 5000 I, a new
#: track's first detection not a hit, boxes without depth dropped.
PUBLISHED = dict(assoc="published", kf_p0_v_mps=0.0, kf_p0_a_mps2=0.0, birth_hit=False,
                 depthless_update=False, track_empty_frames=False, min_measured=1)


def published_F(dt: float) -> np.ndarray:
    """sort_ros Tracker.cpp transitionMatrix, row by row (state p3, area, aspect, v3,
    v_area, v_aspect, a3)."""
    F = np.eye(13)
    for i in range(3):
        F[i, 5 + i] = dt
        F[i, 10 + i] = 0.5 * dt * dt
        F[5 + i, 10 + i] = dt
    F[3, 8] = dt
    F[4, 9] = dt
    return F


def test_one_predict_update_step_by_hand():
    dt, q, r, p0 = 1 / 30, 10.0, 1.0, 5000.0
    z0 = np.array([1000.0, -200.0, 1500.0, 64.0, 1.0])
    z1 = np.array([980.0, -195.0, 1497.0, 70.0, 1.1])
    kf = CaKalman(z0, dt, q, r, p0)
    kf.predict()
    kf.update(z1)
    F = published_F(dt)
    H = np.hstack([np.eye(5), np.zeros((5, 8))])
    x = np.concatenate([z0, np.zeros(8)])
    P = p0 * np.eye(13)
    x1 = F @ x
    P1 = F @ P @ F.T + q * np.eye(13)
    S = H @ P1 @ H.T + r * np.eye(5)
    K = P1 @ H.T @ np.linalg.inv(S)
    x2 = x1 + K @ (z1 - H @ x1)
    P2 = (np.eye(13) - K @ H) @ P1
    np.testing.assert_allclose(kf.x, x2, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(kf.P, P2, rtol=1e-12, atol=1e-9)
    # scalar spot checks: predicted position variance and its gain
    pp = p0 * (1 + dt**2 + (0.5 * dt * dt) ** 2) + q
    assert P1[0, 0] == pytest.approx(pp)
    k = pp / (pp + r)
    assert kf.x[0] == pytest.approx(1000.0 + k * (980.0 - 1000.0))
    assert kf.P[0, 0] == pytest.approx((1 - k) * pp)


def test_prediction_sigma_grows_with_time():
    kf = CaKalman(np.array([0, 0, 3000.0, 50.0, 1.0]), 1 / 30, 10.0, 1.0, 5000.0)
    for i in range(20):
        kf.predict()
        kf.update(np.array([10.0 * i, 0.0, 3000.0 - 200 * i, 50.0, 1.0]))
    s = kf.position_sigma(np.array([0, 6, 30, 90]))
    assert np.all(np.diff(s) > 0)
    assert s[0] == pytest.approx(np.sqrt(np.linalg.eigvalsh(kf.P[:3, :3])[-1]))


def _box(u: float, v: float, w: float = 20.0) -> BallBox:
    return BallBox(u - w / 2, v - w / 2, u + w / 2, v + w / 2, 1.0)


def _lift(b: BallBox, Z: float) -> np.ndarray:
    u, v = b.center
    return np.array([(u - 320.0) * Z / 380.0, (v - 240.0) * Z / 380.0, Z])


def _image(boxes: list[BallBox]) -> np.ndarray:
    img = np.full((480, 640, 3), 100, np.uint8)
    for b in boxes:
        img[int(b.y1):int(b.y2), int(b.x1):int(b.x2)] = (204, 230, 51)
    return cv2.cvtColor(img, cv2.COLOR_RGB2HSV)


def test_association_two_tracks_by_hand():
    cfg = BaselineConfig(**PUBLISHED)
    sort = Sort3D(cfg)
    A, B = _box(200, 240), _box(440, 240)
    assert sort.update([(A, _lift(A, 3.0)), (B, _lift(B, 3.0))], 0.0, _image([A, B]), CAM,
                       np.eye(4)) == []  # the first call only creates tracks
    assert [t.track_id for t in sort.trackers] == [1, 2]
    A2, B2, far = _box(202, 240), _box(438, 240), _box(320, 60)
    dets = [(B2, _lift(B2, 3.0)), (far, _lift(far, 3.0)), (A2, _lift(A2, 3.0))]
    hsv = _image([A2, B2, far])
    # hand cost: the predicted boxes equal A and B (zero velocity, same area/aspect)
    iou = (18 * 20) / (2 * 400 - 18 * 20)

    def hist(b: BallBox, pad: int) -> np.ndarray:
        x1, y1 = int(b.x1), int(b.y1)
        roi = hsv[y1:y1 + int(b.height) + pad, x1:x1 + int(b.width) + pad]
        return cv2.calcHist([np.ascontiguousarray(roi)], [0, 1], None, [50, 60],
                            [0, 180, 0, 256])

    d_B = cv2.compareHist(hist(A, 1), hist(A2, 0), cv2.HISTCMP_BHATTACHARYYA)
    for tr in sort.trackers:
        tr.predict()
    C = sort.cost_matrix([A, B], [B2, far, A2], hsv)
    assert C[0, 2] == pytest.approx(0.9 * (1 - iou) + 0.2 * d_B)
    assert C[0, 0] > 0.85 and C[1, 1] > 0.85  # no overlap: cannot match
    # undo the manual predict and run the real call
    sort2 = Sort3D(cfg)
    sort2.update([(A, _lift(A, 3.0)), (B, _lift(B, 3.0))], 0.0, _image([A, B]), CAM, np.eye(4))
    sort2.update(dets, 1 / 30, hsv, CAM, np.eye(4))
    by_id = {t.track_id: t for t in sort2.trackers}
    assert set(by_id) == {1, 2, 3}  # the far box starts track 3
    np.testing.assert_allclose(by_id[1].hist_p[-1], _lift(A2, 3.0))
    np.testing.assert_allclose(by_id[2].hist_p[-1], _lift(B2, 3.0))
    assert by_id[1].hits == by_id[2].hits == 1 and by_id[3].hits == 0
    # confirmation: reported from the third consecutive hit (minHits = 3) on
    out = []
    for k in range(3):
        a, b = _box(204 + 2 * k, 240), _box(436 - 2 * k, 240)
        out = sort2.update([(a, _lift(a, 3.0)), (b, _lift(b, 3.0))], (2 + k) / 30,
                           _image([a, b]), CAM, np.eye(4))
        assert len(out) == (0 if k == 0 else 2)  # hit streak 2, 3, 4
    assert sorted(t.track_id for t in out) == [1, 2]
    assert 3 not in {t.track_id for t in sort2.trackers}  # unmatched > maxAge: deleted


def test_idealised_fit_recovers_p0_v0():
    g = 9.81
    p0, v0 = np.array([4.5, 0.3, 1.7]), np.array([-6.0, -0.4, 2.1])
    t = 0.8 + np.arange(12) / 30
    t_ref = t[-1]
    s = t - t_ref
    p = p0 + v0 * s[:, None] + 0.5 * np.array([0, 0, -g]) * s[:, None] ** 2
    P0, V0 = ballistic_fit(t, p, t_ref, g)
    np.testing.assert_allclose(P0, p0, atol=1e-6)
    np.testing.assert_allclose(V0, v0, atol=1e-6)
    Pp, Vp = predict_idealised(P0, V0, np.array([0.0, 0.2]), g)
    np.testing.assert_allclose(Pp[1], p0 + 0.2 * v0 + [0, 0, -0.5 * g * 0.04], atol=1e-6)
    np.testing.assert_allclose(Vp[1], v0 + [0, 0, -g * 0.2], atol=1e-6)


def test_as_coded_prediction_keeps_velocity():
    p, v, a = np.array([1.0, 2.0, 3.0]), np.array([-5.0, 0.0, 1.0]), np.array([0, 0, -9.0])
    P, V = predict_as_coded(p, v, a, 0.2, 15)
    x = p.copy()
    for i in range(1, 16):  # the public code's loop
        x = x + v * 0.2 + 0.5 * a * 0.04
        np.testing.assert_allclose(P[i], x)
    np.testing.assert_allclose(V, np.broadcast_to(v, (16, 3)))


def test_perception_without_colour_depth_or_pose_reports_no_detection():
    bp = BallPerception(BaselineConfig(), 0)
    rgb = np.full((480, 640, 3), 128, np.uint8)
    depth = np.full((480, 640), 3.0, np.float32)
    for f, why in [(RgbdFrame(1, None, depth, CAM, np.eye(4)), "no_rgb"),
                   (RgbdFrame(2, rgb, None, CAM, np.eye(4)), "no_depth"),
                   (RgbdFrame(3, rgb, depth, CAM, None), "no_pose"),
                   (RgbdFrame(4, rgb, depth, None, np.eye(4)), "no_camera")]:
        out = bp.step(f, None)
        assert out.skipped == why and not out.tracks and not out.threats
    out = bp.step(RgbdFrame(5, rgb, depth, CAM, np.eye(4)), np.zeros(3))
    assert out.skipped is None and out.detections == [] and out.threats == []


def test_perception_tracks_a_rendered_ball_and_predicts():
    """A ball flying towards the camera (identity pose), drawn as a disc with exact depth:
    confirmed on its third detection (minHits, the first counts); both prediction modes
    give 16 samples."""
    for mode in ("as_coded", "idealised"):
        cfg = BaselineConfig(prediction=mode)
        bp = BallPerception(cfg, 0)
        threats = []
        for k in range(8):
            t = k / 30
            p = np.array([0.1, -0.2 + 0.5 * t, 4.0 - 6.0 * t])  # camera frame = world
            u, v = 320 + 380 * p[0] / p[2], 240 + 380 * p[1] / p[2]
            r = 380 * 0.0335 / p[2]
            rgb = np.full((480, 640, 3), 110, np.uint8)
            cv2.circle(rgb, (int(round(u)), int(round(v))), int(round(r)), (204, 230, 51), -1)
            depth = np.full((480, 640), 8.0, np.float32)
            cv2.circle(depth, (int(round(u)), int(round(v))), int(round(r)), float(p[2]), -1)
            out = bp.step(RgbdFrame(int(t * 1e9), rgb, depth, CAM, np.eye(4)), np.zeros(3))
            assert len(out.lifted) == 1
            threats += out.threats
            if k < 2:
                assert not out.tracks
        assert threats and threats[0].created_s == pytest.approx(2 / 30)
        th = threats[-1]
        assert th.t_s.shape == (16,) and th.p.shape == (16, 3) and th.mode == mode
        assert np.all(np.diff(th.sigma_m) > 0)
        assert th.v[0, 2] < -3.0  # approaching


# ------------------------------------------------------------- gated 3D-SORT (default)


def _fast_ball(n: int, depth_every: int = 1, speed: float = 10.0, Z: float = 4.0,
               w: float = 7.0) -> list[list[tuple]]:
    """A ball crossing the view at ``speed`` m/s at depth Z, 30 Hz (camera = world):
    per frame one detection ``(box, p_world or None, ray)``; only every
    ``depth_every``-th frame has a valid depth."""
    out = []
    for k in range(n):
        p = np.array([-1.0 + speed * k / 30, 0.1, Z])
        b = _box(320 + 380 * p[0] / Z, 240 + 380 * p[1] / Z, w)
        ray = np.array([(b.center[0] - 320) / 380, (b.center[1] - 240) / 380, 1.0])
        out.append([(b, p if k % depth_every == 0 else None, ray)])
    return out


def test_a_10_mps_ball_at_30_hz_is_kept_and_confirms_at_min_hits():
    frames = _fast_ball(10)
    (b0, _, _), (b1, _, _) = frames[0][0], frames[1][0]
    assert b1.center[0] - b0.center[0] > 30 and b1.x1 > b0.x2  # 31.7 px: no overlap at all
    # published association: every frame starts a new track, none ever confirms
    pub = Sort3D(BaselineConfig(**PUBLISHED))
    assert not any(pub.update(d, k / 30, None, CAM, np.eye(4)) for k, d in enumerate(frames))
    assert pub._next_id - 1 == len(frames)
    # gated: one track, confirmed at the third detection (minHits = 3) and on every later one
    sort = Sort3D(BaselineConfig())
    conf = [sort.update(d, k / 30, None, CAM, np.eye(4)) for k, d in enumerate(frames)]
    assert [len(c) for c in conf] == [0, 0] + [1] * 8
    assert {c[0].track_id for c in conf if c} == {1} and sort._next_id == 2
    v = sort.trackers[0].kf.x[5:8] * 1e-3
    np.testing.assert_allclose(v, [10.0, 0.0, 0.0], atol=0.05)


def test_gate_is_the_mahalanobis_distance_closed_form():
    cfg = BaselineConfig(gate_sigma_m=0.05, gate_sigma_per_m2=0.01)
    sort = Sort3D(cfg)
    b = _box(320, 240)
    sort.update([(b, np.array([0.0, 0.0, 3.0]))], 0.0, None, CAM, np.eye(4))
    tr = sort.trackers[0]
    p_var_mm2 = 2500.0
    tr.kf.P[:3, :3] = p_var_mm2 * np.eye(3)  # isotropic: d^2 = |e|^2 / (p + sigma^2)
    e = np.array([0.1, -0.2, 0.05])
    sig = 0.05 + 0.01 * 3.0 ** 2
    want = float(e @ e) / (p_var_mm2 * 1e-6 + sig * sig)
    assert sort.gate(tr, np.array([0.0, 0.0, 3.0]) + e, 3.0) == pytest.approx(want, rel=1e-12)


def test_bearing_only_update_keeps_the_predicted_range():
    """Isotropic prior P = p I and R = r I + s d d^T: the gain is p / (p + r) across the
    ray and p / (p + r + s) along it (closed form)."""
    cfg = BaselineConfig()
    sort = Sort3D(cfg)
    kf = CaKalman(np.array([0.0, 0.0, 3000.0, 49.0, 1.0]), cfg.kf_dt_s, cfg.kf_q, cfg.kf_r,
                  cfg.kf_p0)
    kf.P[:3, :3] = 400.0 * np.eye(3)
    kf.P[:3, 5:] = kf.P[5:, :3] = 0.0
    d = np.array([0.0, 0.0, 1.0])  # the ray is the camera z axis
    z = np.array([50.0, -30.0, 3400.0, 49.0, 1.0])  # 5 cm / 3 cm across, 40 cm along
    R = sort._ray_noise(d)
    x = kf.update(z, R)
    p, r, s = 400.0, cfg.kf_r, (cfg.depthless_sigma_m / cfg.kf_length_unit_m) ** 2
    np.testing.assert_allclose(x[:2], np.array([50.0, -30.0]) * p / (p + r), rtol=1e-9)
    assert x[2] == pytest.approx(3000.0 + 400.0 * p / (p + r + s), rel=1e-9)
    assert abs(x[2] - 3000.0) < 1.0  # the range stays the prediction's (within 1 mm)


def test_a_box_without_depth_updates_a_track_and_never_reports_one_alone():
    cfg = BaselineConfig()
    frames = _fast_ball(9, depth_every=3)  # depth on frames 0, 3, 6 only
    sort = Sort3D(cfg)
    conf = [sort.update(d, k / 30, None, CAM, np.eye(4)) for k, d in enumerate(frames)]
    # one track throughout; reported from the frame its second measured point arrives
    assert sort._next_id == 2
    assert [len(c) for c in conf] == [0, 0, 0, 1, 1, 1, 1, 1, 1]
    assert sort.trackers[0].hist_t == pytest.approx([0.0, 0.1, 0.2])  # measured only
    # bearing-only frames follow the ball across the image
    b8 = frames[8][0][0]
    pred = sort.trackers[0].kf.x[:3] * 1e-3
    assert abs(380 * pred[0] / pred[2] + 320 - b8.center[0]) < 2.0
    # without depth: a bearing-only track (no measured point) that is never reported; with
    # depthless_birth off, nothing starts
    lone = Sort3D(cfg)
    for k, d in enumerate(_fast_ball(5, depth_every=99)[1:]):
        assert lone.update(d, k / 30, None, CAM, np.eye(4)) == []
    assert len(lone.trackers) == 1 and lone.trackers[0].hist_t == []
    assert lone.trackers[0].hit_streak == 4
    off = Sort3D(BaselineConfig(depthless_birth=False))
    for k, d in enumerate(_fast_ball(5, depth_every=99)[1:]):
        assert off.update(d, k / 30, None, CAM, np.eye(4)) == []
    assert off.trackers == []


def test_a_ball_first_seen_without_depth_confirms_at_min_hits_of_being_seen():
    """Frame 0 without depth starts a bearing-only track at the apparent-size range
    (fx d / w along its ray); its first measured point (frame 1) restarts the filter there
    and keeps the hit; frame 2 (the third hit, second measured point) reports it. With
    depthless_birth off the streak starts at frame 1 and the report comes a frame later."""
    cfg = BaselineConfig()
    frames = _fast_ball(6)
    b0, _, ray0 = frames[0][0]
    frames[0] = [(b0, None, ray0)]
    sort = Sort3D(cfg)
    sort.update(frames[0], 0.0, None, CAM, np.eye(4))
    tr = sort.trackers[0]
    Z = 380 * cfg.ball_diameter_m / 7.0  # the box is 7 px: 3.64 m for a ball at 4 m
    np.testing.assert_allclose(tr.kf.x[:3] * 1e-3, Z * ray0, rtol=1e-12)
    d = ray0 / np.linalg.norm(ray0)
    along = d @ tr.kf.P[:3, :3] @ d * 1e-6
    assert along == pytest.approx(cfg.kf_p0 * 1e-6 + (0.3 * Z * np.linalg.norm(ray0)) ** 2,
                                  rel=1e-9)
    conf = [sort.update(d_, k / 30, None, CAM, np.eye(4)) for k, d_ in enumerate(frames[1:], 1)]
    assert [len(c) for c in conf] == [0, 1, 1, 1, 1]
    assert sort._next_id == 2 and tr.hist_t == pytest.approx([1 / 30, 2 / 30, 3 / 30,
                                                              4 / 30, 5 / 30])
    off = Sort3D(BaselineConfig(depthless_birth=False))
    conf = [off.update(d_, k / 30, None, CAM, np.eye(4)) for k, d_ in enumerate(frames)]
    assert [len(c) for c in conf] == [0, 0, 0, 1, 1, 1]


def test_published_p0_learns_almost_no_velocity_the_thrown_ball_prior_does():
    """Second update of a ball moving 333 mm a frame. Published P0 = 5000 I: velocity gain
    (closed form, first order in dt) dt P0 / (P0 (1 + dt^2 + dt^4/4) + Q + R) per mm; the
    prior of the default config recovers the displacement / dt."""
    cfg = BaselineConfig()
    dt, q, r, p0 = cfg.kf_dt_s, cfg.kf_q, cfg.kf_r, cfg.kf_p0
    z0 = np.array([0.0, 0.0, 4000.0, 49.0, 1.0])
    z1 = z0 + np.array([333.3, 0, 0, 0, 0])
    kf = CaKalman(z0, dt, q, r, p0)
    kf.predict()
    kf.update(z1)
    p_vp = p0 * (dt + dt**3 / 2)  # P_v,p after one predict
    p_pp = p0 * (1 + dt**2 + dt**4 / 4) + q
    assert kf.x[5] == pytest.approx(333.3 * p_vp / (p_pp + r), rel=1e-9)
    assert kf.x[5] < 0.002 * 333.3 / dt  # ~0.1 % of 10 m/s
    u = cfg.kf_length_unit_m
    kf2 = CaKalman(z0, dt, q, r, p0, (cfg.kf_p0_v_mps / u) ** 2, (cfg.kf_p0_a_mps2 / u) ** 2)
    kf2.predict()
    kf2.update(z1)
    assert kf2.x[5] == pytest.approx(333.3 / dt, rel=0.03)  # the a prior takes ~2 %


def test_fit_sigma_matches_monte_carlo():
    """The fixed-g fit's predicted position std against 4000 noisy repetitions (seed 0)."""
    rng = np.random.default_rng(0)
    t = np.arange(4) / 30.0
    t_ref = t[-1]
    s_pred = np.array([0.0, 0.2, 0.4])
    p0, v0, sig = np.array([3.0, 0.2, 1.5]), np.array([-8.0, 0.5, 2.0]), 0.04
    clean = p0 + v0 * (t - t_ref)[:, None] + 0.5 * np.array([0, 0, -9.81]) * \
        ((t - t_ref) ** 2)[:, None]
    preds = []
    for _ in range(4000):
        P0, V0 = ballistic_fit(t, clean + rng.normal(0, sig, clean.shape), t_ref)
        preds.append(predict_idealised(P0, V0, s_pred)[0])
    emp = np.std(np.array(preds), axis=0).mean(axis=1)  # per horizon, mean over axes
    np.testing.assert_allclose(fit_sigma(t - t_ref, s_pred, sig), emp, rtol=0.05)


def test_unknown_association_or_prediction_mode_is_a_config_error():
    from dodgelab.errors import ConfigError

    for bad in (dict(assoc="iou"), dict(prediction="kalman")):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            BallPerception(BaselineConfig(**bad), 0)
