"""Tracking metrics: evo's association, Umeyama, errors, and the §IV-B report."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dodgelab.bench.papt import Throw, synthetic_stream, throw_wrist
from dodgelab.errors import MissingRoleError
from dodgelab.metrics.report_tracking import joint_track, run_papt, run_tracking_metrics
from dodgelab.metrics.tracking import (
    MetricsError,
    associate,
    detection_range,
    latency_summary,
    prediction_error_after_release,
    reference_velocity,
    release_time_error,
    tracking_errors,
    umeyama,
)
from dodgelab.perception.papt import predict
from dodgelab.types import PoseTrack, ReleaseCandidate

RNG = np.random.default_rng(11)


def _brute_associate(t_ref, t_est, max_diff, offset):
    """evo's rule written out: shorter vs longer, nearest by argmin, |dt| <= max_diff."""
    est_longer = len(t_est) > len(t_ref)
    short, long_ = (t_ref, t_est) if est_longer else (t_est, t_ref)
    off = offset if est_longer else -offset
    pairs = []
    for i, s in enumerate(short):
        d = np.abs((long_ + off) - s)
        j = int(np.argmin(d))
        if d[j] <= max_diff:
            pairs.append((i, j))
    if not pairs:
        return np.zeros(0, int), np.zeros(0, int)
    a, b = np.array(pairs).T
    return (a, b) if est_longer else (b, a)


@pytest.mark.parametrize("n_ref,n_est", [(600, 150), (120, 400), (200, 200), (5, 3)])
@pytest.mark.parametrize("offset", [0.0, 0.004, -0.013])
def test_associate_matches_brute_force(n_ref, n_est, offset):
    t_ref = np.sort(RNG.uniform(0, 5, n_ref))
    t_est = np.sort(RNG.uniform(-0.2, 5.2, n_est))
    got = associate(t_ref, t_est, 0.01, offset)
    want = _brute_associate(t_ref, t_est, 0.01, offset)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_associate_against_evo_when_available():
    evo_sync = pytest.importorskip("evo.core.sync")
    t_ref = np.arange(0, 4, 1 / 120) + RNG.normal(0, 1e-4, 480)
    t_est = np.arange(0.003, 4, 1 / 30)
    for offset in (0.0, 0.006):
        i_s, i_l = evo_sync.matching_time_indices(t_est, t_ref, 0.01, -offset)
        got = associate(t_ref, t_est, 0.01, offset)
        np.testing.assert_array_equal(got[1], i_s)
        np.testing.assert_array_equal(got[0], i_l)


def test_umeyama_recovers_known_transform():
    x = RNG.normal(size=(50, 3))
    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    t = np.array([1.0, -2.0, 0.5])
    R_, t_, c_ = umeyama(x, x @ R.T + t)
    np.testing.assert_allclose(R_, R, atol=1e-12)
    np.testing.assert_allclose(t_, t, atol=1e-12)
    assert c_ == 1.0
    R_, t_, c_ = umeyama(x, 2.5 * x @ R.T + t, with_scale=True)
    assert c_ == pytest.approx(2.5)
    # a mirrored target still yields a proper rotation
    R_m = umeyama(x, x * [1, 1, -1])[0]
    assert np.linalg.det(R_m) == pytest.approx(1.0)
    with pytest.raises(MetricsError):
        umeyama(np.outer(np.arange(5.0), [1, 0, 0]), np.outer(np.arange(5.0), [0, 1, 0]))


def test_tracking_errors_offset_and_alignment():
    t_ref = np.arange(0, 3, 1 / 120)
    p_ref = np.stack([np.sin(t_ref), np.cos(2 * t_ref), 0.3 * t_ref], axis=1)
    t_est = t_ref[::4] + 0.002
    bias = np.array([0.01, -0.02, 0.03])
    r = tracking_errors(t_ref, p_ref, t_est, p_ref[::4] + bias)
    assert r["pairs"] == len(t_est)
    assert r["position"]["rmse_m"] == pytest.approx(np.linalg.norm(bias))
    np.testing.assert_allclose(r["position"]["mean_xyz_m"], bias)
    np.testing.assert_allclose(r["position"]["rmse_xyz_m"], np.abs(bias))
    assert r["settings"] == {"t_max_diff": 0.01, "t_offset": 0.0, "align": "none"}
    R = Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix()
    moved = p_ref[::4] @ R.T + [1.0, 2.0, 3.0]
    assert tracking_errors(t_ref, p_ref, t_est, moved)["position"]["rmse_m"] > 0.5
    a = tracking_errors(t_ref, p_ref, t_est, moved, align="se3")
    assert a["position"]["rmse_m"] < 1e-9
    with pytest.raises(MetricsError):
        tracking_errors(t_ref, p_ref, t_est + 10.0, p_ref[::4])
    with pytest.raises(MetricsError):
        tracking_errors(t_ref, p_ref, t_est, p_ref[::4], align="sim7")


def test_reference_velocity_exact_for_quadratic_on_uneven_stamps():
    t = np.cumsum(RNG.uniform(0.006, 0.011, 200))
    p = np.stack([3 * t**2 - t, 0.5 * t, -2 * t**2], axis=1)
    v = reference_velocity(t, p)
    want = np.stack([6 * t - 1, 0.5 + 0 * t, -4 * t], axis=1)
    np.testing.assert_allclose(v[1:-1], want[1:-1], atol=1e-9)
    # a dropout: one-sided differences next to it, an isolated sample gives NaN
    t2 = np.r_[t[:50], t[50] + 0.5, t[51:] + 1.0]
    v2 = reference_velocity(t2, p, max_gap_s=0.1)
    assert np.isnan(v2[50]).all()
    np.testing.assert_allclose(v2[49], (p[49] - p[48]) / (t2[49] - t2[48]))


def test_velocity_errors_and_nan_reference():
    t = np.arange(0, 1, 0.01)
    p = np.zeros((100, 3))
    v_ref = np.zeros((100, 3))
    v_ref[10] = np.nan
    v_est = np.tile([0.3, 0.0, 0.4], (100, 1))
    r = tracking_errors(t, p, t, p, v_ref, v_est)
    assert r["velocity"]["rmse_mps"] == pytest.approx(0.5)
    assert r["velocity"]["max_mps"] == pytest.approx(0.5)
    assert r["velocity"]["pairs"] == 99


def test_detection_range_and_latency_summary():
    cam = np.zeros((3, 3))
    per = np.array([[3.0, 0, 0], [0, 6.0, 0], [0, 0, 9.0]])
    assert detection_range(cam, per, [True, True, False]) == 6.0
    assert detection_range(cam, per, [False] * 3) is None
    s = latency_summary([{"depth": float(i), "spline": 1.0} for i in range(101)])
    assert s["depth"]["p50"] == 50.0 and s["depth"]["max"] == 100.0 and s["spline"]["p95"] == 1.0


def _cand(tl, created, p0=(0, 0, 2.0), v0=(5.0, 0, 1.0)):
    return ReleaseCandidate(tl, np.array(p0), np.array(v0), 0.8, created)


def test_release_time_error_and_prediction_error():
    cands = [_cand(1.00, 1.02), _cand(1.10, 1.12), _cand(1.16, 1.18)]
    r = release_time_error(cands, 1.12)
    assert r["first_error_s"] == pytest.approx(-0.12)
    assert r["nearest_error_s"] == pytest.approx(-0.02)
    assert r["lead_s"] == pytest.approx(0.10)
    assert release_time_error(cands, 1.0, joint=0) is None
    # a projectile that follows eq. 2 exactly from the candidate nearest the truth
    t = np.arange(1.10, 2.0, 1 / 120)
    p = predict(np.array([0, 0, 2.0]), np.array([5.0, 0, 1.0]), t - 1.10)
    e = prediction_error_after_release(cands, t, p, t_release_s=1.10)
    assert e["t_release_used_s"] == 1.10
    assert all(v < 1e-3 for v in e["error_m"].values())  # linear interpolation of a parabola
    e2 = prediction_error_after_release(cands, t, p + [0.1, 0, 0], t_release_s=1.10)
    assert e2["error_m"]["0.2"] == pytest.approx(0.1, abs=1e-3)
    e3 = prediction_error_after_release(cands, t[:20], p[:20], t_release_s=1.10)
    assert e3["error_m"]["0.3"] is None


def _wrist_track(t0_ns, marker_offset=(0.0, 0.0, 0.03), rate=120.0, dur=2.0):
    tm = np.arange(0, dur, 1 / rate)
    p, _, _ = throw_wrist(tm)
    return PoseTrack("wrist", t0_ns + np.round(tm * 1e9).astype(np.int64),
                     p + np.asarray(marker_offset), np.tile([0, 0, 0, 1.0], (len(tm), 1)))


def test_run_tracking_metrics_report_keys_and_offset_kept():
    stream = synthetic_stream(60, depth_noise_m=0.01, pixel_noise=0.5, seed=4)
    frames = [f for f, _ in stream]
    t0 = frames[0].stamp_ns
    th = Throw()
    tb = np.arange(th.t_release, 2.0, 1 / 120)
    pb = predict(throw_wrist(th.t_release)[0][0], 1.2 * throw_wrist(th.t_release)[1][0],
                 tb - th.t_release)
    ball = PoseTrack("ball", t0 + np.round(tb * 1e9).astype(np.int64), pb,
                     np.tile([0, 0, 0, 1.0], (len(tb), 1)))
    frames[3].keypoints = None  # a frame without keypoints
    r = run_tracking_metrics(frames, {"wrist": _wrist_track(t0), "ball": ball},
                             gt={"t_release_s": th.t_release})
    for key in ("rmse_m", "max_m", "mean_xyz_m", "rmse_xyz_m"):
        assert key in r["position"]
    assert {"rmse_mps", "max_mps"} <= set(r["velocity"])
    assert r["settings"]["t_max_diff"] == 0.01 and r["settings"]["t_offset"] == 0.0
    assert r["settings"]["align"] == "none"
    assert {"depth", "lift", "spline", "candidates", "total"} <= set(r["latency_ms"])
    assert "p50" in r["latency_ms"]["depth"]
    assert r["frames"]["skipped"] == {"no_keypoints": 1} and r["frames"]["total"] == 60
    assert r["pairs"] == r["estimates"] > 40
    # the 3 cm fixture offset is in the error, not subtracted
    assert r["position"]["mean_xyz_m"][2] == pytest.approx(-0.03, abs=0.01)
    assert 0.02 < r["position"]["rmse_m"] < 0.06
    assert r["detection"]["range_m"] == pytest.approx(4.2, abs=0.2)
    assert r["release"]["lead_s"] > 0
    assert set(r["prediction"]["error_m"]) == {"0.1", "0.2", "0.3"}
    with pytest.raises(MetricsError, match="collinear"):  # a straight throw: SE(3) undefined
        run_tracking_metrics(frames, {"wrist": _wrist_track(t0)}, align="se3")
    with pytest.raises(MissingRoleError):
        run_tracking_metrics(frames, {})


def test_joint_track_picks_the_tracked_person():
    outs = run_papt([f for f, _ in synthetic_stream(20)])
    jt = joint_track(outs, "right_wrist")
    assert jt.person_id == 1 and len(jt) == 15 and jt.p.shape == (15, 3)
    assert len(joint_track(outs, "nose")) == 0
