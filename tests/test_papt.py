"""PAPT: smoothing spline, ballistics, candidates on an analytic throw, robustness."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.interpolate import UnivariateSpline, make_interp_spline, make_splrep

from dodgelab.bench import BenchContext
from dodgelab.bench.papt import Throw, bench_papt_frame, synthetic_stream, throw_wrist
from dodgelab.config import PerceptionConfig
from dodgelab.perception.papt import (
    Papt,
    predict,
    predict_velocity,
    survival_time,
)
from dodgelab.perception.spline import SmoothingSpline
from dodgelab.types import LEFT_WRIST, RIGHT_WRIST, Keypoints2D, Person2D

RNG = np.random.default_rng(7)
T_N = np.sort(np.linspace(0.0, 0.3, 10) + RNG.uniform(-0.004, 0.004, 10))  # jittered 30 Hz


# ------------------------------------------------------------------ smoothing spline


def test_spline_derivatives_of_known_cubic_exact_for_any_smoothing():
    y = np.stack([1 + 2 * T_N - 3 * T_N**2 + 4 * T_N**3, -T_N**3, 0.5 + 0 * T_N], axis=1)
    tg = np.linspace(T_N[0], T_N[-1], 37)
    for s in (0.0, 1e-4, 1.0):
        sp = SmoothingSpline.fit(T_N, y, s)
        k = sp.kinematics(tg)
        np.testing.assert_allclose(k[0][:, 0], 1 + 2 * tg - 3 * tg**2 + 4 * tg**3, atol=1e-10)
        np.testing.assert_allclose(k[1][:, 0], 2 - 6 * tg + 12 * tg**2, atol=1e-8)
        np.testing.assert_allclose(k[2][:, 0], -6 + 24 * tg, atol=1e-6)
        np.testing.assert_allclose(k[2][:, 1], -6 * tg, atol=1e-6)
        np.testing.assert_allclose(k[1][:, 2], 0, atol=1e-8)
        for nu in range(3):
            np.testing.assert_allclose(sp(tg, nu), k[nu], atol=1e-9)


def test_spline_interpolates_quintic_with_zero_smoothing_like_scipy():
    y = np.sin(9 * T_N) + T_N**5
    sp = SmoothingSpline.fit(T_N, y, 0.0)
    ref = make_interp_spline(T_N, y, k=3)  # not-a-knot = knots t_2..t_{n-3}
    tg = np.linspace(T_N[0], T_N[-1], 41)
    for nu in range(3):
        np.testing.assert_allclose(sp(tg, nu)[:, 0], ref(tg, nu), atol=1e-8 * 10**nu)


def test_spline_matches_fitpack_smoothing_on_the_same_knots():
    y = np.sin(8 * T_N) + RNG.normal(0, 0.02, T_N.size)
    knots = np.r_[[T_N[0]] * 4, T_N[2:-2], [T_N[-1]] * 4]
    tg = np.linspace(T_N[0], T_N[-1], 41)
    for s in (1e-4, 5e-4, 1e-3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = make_splrep(T_N, y, k=3, s=s, t=knots)
        fp = float(((ref(T_N) - y) ** 2).sum())  # FITPACK meets s to 1e-3; use its residual
        sp = SmoothingSpline.fit(T_N, y, fp)
        assert sp.rss[0] == pytest.approx(fp, rel=1e-8)
        for nu in range(3):
            np.testing.assert_allclose(sp(tg, nu)[:, 0], ref(tg, nu), atol=1e-7 * 10**nu)


def test_spline_large_smoothing_is_least_squares_cubic_like_univariatespline():
    y = np.sin(8 * T_N) + RNG.normal(0, 0.02, T_N.size)
    sp = SmoothingSpline.fit(T_N, y, 10.0)
    us = UnivariateSpline(T_N, y, k=3, s=10.0)
    tg = np.linspace(T_N[0], T_N[-1], 41)
    for nu in range(3):
        np.testing.assert_allclose(sp(tg, nu)[:, 0], us(tg, nu), atol=1e-8 * 10**nu)
    np.testing.assert_allclose(sp(tg)[:, 0], np.polyval(np.polyfit(T_N, y, 3), tg), atol=1e-9)


def test_spline_residual_reaches_s_per_column():
    y = np.stack([np.sin(8 * T_N), np.cos(11 * T_N), T_N**4 * 50], axis=1)
    y = y + RNG.normal(0, 0.02, y.shape)
    s = 1e-3
    sp = SmoothingSpline.fit(T_N, y, s)
    res = ((sp(T_N) - y) ** 2).sum(axis=0)
    lsq = [((np.polyval(np.polyfit(T_N, y[:, k], 3), T_N) - y[:, k]) ** 2).sum() for k in range(3)]
    for k in range(3):
        assert res[k] == pytest.approx(min(s, lsq[k]), rel=1e-7)


# ----------------------------------------------------------------------- ballistics


def test_predict_and_survival_closed_form():
    p0, v0, g = np.array([1.0, 2.0, 1.5]), np.array([-6.0, 0.5, 2.0]), 9.81
    t = np.array([0.0, 0.1, 0.35])
    P = predict(p0, v0, t, g)
    for i, ti in enumerate(t):
        np.testing.assert_allclose(P[i], [1 - 6 * ti, 2 + 0.5 * ti, 1.5 + 2 * ti - 0.5 * g * ti**2])
    np.testing.assert_allclose(predict_velocity(v0, 0.2, g), [-6.0, 0.5, 2.0 - 0.2 * g])
    ts = survival_time(p0, v0, 0.0, g, horizon=5.0)
    assert ts == pytest.approx((2.0 + np.sqrt(4.0 + 2 * g * 1.5)) / g)
    assert predict(p0, v0, ts, g)[2] == pytest.approx(0.0, abs=1e-12)
    # vectorised, horizon cap, already below the floor, g = 0
    P0 = np.array([[0, 0, 1.5], [0, 0, 100.0], [0, 0, -0.1]])
    V0 = np.zeros((3, 3))
    np.testing.assert_allclose(survival_time(P0, V0, 0.0, g, 2.0),
                               [np.sqrt(2 * 1.5 / g), 2.0, 0.0])
    assert survival_time(p0, np.array([0, 0, -3.0]), 0.0, 0.0, 9.0) == pytest.approx(0.5)
    assert survival_time(p0, np.array([0, 0, 1.0]), 0.0, 0.0, 9.0) == 9.0


# ------------------------------------------------------------------ papt on streams


def _run(stream, cfg=None):
    cfg = cfg or PerceptionConfig()
    papt = Papt(cfg, stream[0][0].stamp_ns)
    return papt, [papt.step(f, k) for f, k in stream]


def test_candidates_on_analytic_throw():
    th = Throw()
    papt, outs = _run(synthetic_stream(60, throw=th))
    cands = [c for o in outs for c in o.candidates]
    assert cands, "the throw must produce release candidates"
    assert all(c.created_s >= th.t1 for c in cands)  # nothing while the arm is at rest
    assert all(c.person_id == 1 and c.joint == RIGHT_WRIST for c in cands)
    first = min(c.created_s for c in cands)
    assert first <= th.t_release  # the throw is seen before the release
    tl = np.array([c.t_release_s for c in cands])
    assert np.any((tl >= th.t1) & (tl <= th.t_release))
    # grid finer than the frames: instants between frame stamps
    assert np.any(np.abs(tl * 30 - np.round(tl * 30)) > 0.05)
    # candidates in the acceleration phase point along the throw, with eq. 2 survival times
    u = np.asarray(th.u)
    acc = [c for c in cands if th.t1 + 0.03 <= c.t_release_s <= th.t_release]
    assert acc
    for c in acc:
        assert c.v0 @ u / np.linalg.norm(c.v0) > 0.95
        assert c.survival_s == pytest.approx(
            float(survival_time(c.p0, c.v0, 0.0, 9.81, 2.0)))
        assert 0.0 < c.survival_s <= 2.0
    for o in outs:
        assert all(c.created_s == o.t for c in o.candidates)
    # at rest before the throw the spline is still
    rest = [o.joint(RIGHT_WRIST) for o in outs if 0.3 < o.t < th.t1 - 0.01]
    assert rest and all(np.abs(k.v).max() < 1e-6 and np.abs(k.a).max() < 1e-4 for k in rest)
    assert papt.skip_counts == {}


def test_tracked_wrist_follows_truth_with_noise():
    outs = _run(synthetic_stream(60, depth_noise_m=0.01, pixel_noise=0.5, seed=2))[1]
    err = [np.linalg.norm(o.joint(RIGHT_WRIST).p - throw_wrist(o.t)[0][0])
           for o in outs if o.joint(RIGHT_WRIST) is not None]
    assert len(err) >= 50 and np.sqrt(np.mean(np.square(err))) < 0.03
    assert outs[-1].joint(LEFT_WRIST) is not None
    assert set(outs[-1].timings_ms) == {"depth", "lift", "spline", "candidates"}


def test_hand_over_the_resting_wrist_does_not_move_its_3d_point():
    """A hand layer 10 cm nearer than the resting wrist covers 4 of the 7 window rows in
    one frame: the lifted point stays on the wrist (the geometric truth) with the layer
    rule, and jumps towards the camera by the hand's offset without it."""
    stream = synthetic_stream(12)
    frame, kp = stream[-1]
    uv = np.asarray(kp.persons[0].uv).reshape(17, 2)[RIGHT_WRIST]
    u0, v0 = int(round(uv[0])), int(round(uv[1]))
    depth = frame.depth_m.copy()
    depth[v0 - 3:v0 + 1, u0 - 3:u0 + 4] -= 0.10
    stream[-1] = (dataclasses.replace(frame, depth_m=depth), kp)
    truth = throw_wrist(np.array([frame.stamp_ns - stream[0][0].stamp_ns]) * 1e-9)[0][0]
    errs = {}
    for gap in (0.05, 0.0):
        cfg = dataclasses.replace(PerceptionConfig(), depth_layer_gap_m=gap)
        papt = Papt(cfg, stream[0][0].stamp_ns)
        out = [papt.step(f, k) for f, k in stream][-1]
        errs[gap] = float(np.linalg.norm(out.joint(RIGHT_WRIST).p_raw - truth))
    assert errs[0.05] < 0.005 and errs[0.0] > 0.05


def test_default_is_eq2_as_written():
    """The default predictor is eq. 2: v0 of a candidate is the spline's wrist velocity."""
    from dodgelab.config import PAPER, describe

    row = {r["name"]: r for r in describe()}["perception.velocity_gain"]
    assert row["value"] == 1.0 and row["provenance"] == PAPER and "eq. 2" in row["why"]
    outs = _run(synthetic_stream(45))[1]
    cands = [c for o in outs for c in o.candidates]
    assert cands
    for o in outs:
        k = o.joint(RIGHT_WRIST)
        for c in o.candidates:
            if c.joint == RIGHT_WRIST and c.t_release_s == o.t and k is not None:
                np.testing.assert_allclose(c.v0, k.v)


def test_paper_labels_cite_the_paper():
    """Every ``paper`` value outside the baseline (which cites Lu et al.'s code) names
    where in the paper it is stated: an equation, a section or a table."""
    from dodgelab.config import PAPER, describe

    for r in describe():
        if r["provenance"] == PAPER and not r["name"].startswith("baseline."):
            assert any(k in r["why"] for k in ("eq.", "§", "Table")), r["name"]


def test_velocity_gain_scales_v0():
    one = dataclasses.replace(PerceptionConfig(), velocity_gain=1.0)  # eq. 2 as written
    cfg = dataclasses.replace(PerceptionConfig(), velocity_gain=1.25)
    base = [c for o in _run(synthetic_stream(45), one)[1] for c in o.candidates]
    gain = [c for o in _run(synthetic_stream(45), cfg)[1] for c in o.candidates]
    assert len(base) == len(gain) > 0
    for a, b in zip(base, gain, strict=True):
        np.testing.assert_allclose(b.v0, 1.25 * a.v0)


def test_missing_inputs_are_skipped_not_raised():
    stream = synthetic_stream(12)
    papt = Papt(PerceptionConfig(), stream[0][0].stamp_ns)
    f, k = stream[0]
    assert papt.step(f, None).skipped == "no_keypoints"
    assert papt.step(dataclasses.replace(f, depth_m=None), k).skipped == "no_depth"
    assert papt.step(dataclasses.replace(f, camera=None), k).skipped == "no_depth"
    assert papt.step(dataclasses.replace(f, T_world_cam=None), k).skipped == "no_pose"
    assert papt.step(f, Keypoints2D(f.stamp_ns, [])).skipped == "no_persons"
    zero = dataclasses.replace(f, depth_m=np.zeros_like(f.depth_m))
    out = papt.step(zero, k)
    assert out.skipped == "no_valid_wrist" and out.rejected == {"no_depth": 2}
    assert not out.persons[0].valid.any()
    uv = k.persons[0].uv.copy()
    uv[[LEFT_WRIST, RIGHT_WRIST]] = [[-40.0, 100.0], [700.0, 100.0]]
    uv[0] = np.nan
    kp = Keypoints2D(f.stamp_ns, [Person2D(1, uv, k.persons[0].score)])
    out = papt.step(f, kp)
    assert out.skipped == "no_valid_wrist" and out.rejected == {"outside_image": 2}
    low = Keypoints2D(f.stamp_ns, [Person2D(1, k.persons[0].uv, np.full(17, 0.1))])
    assert papt.step(f, low).rejected == {"low_score": 2}
    assert papt.skip_counts == {"no_keypoints": 1, "no_depth": 2, "no_pose": 1, "no_persons": 1,
                                "no_valid_wrist": 3}


def test_person_entering_and_leaving():
    stream = synthetic_stream(60)
    papt = Papt(PerceptionConfig(), stream[0][0].stamp_ns)
    seen2, outs = 0, []
    for i, (f, k) in enumerate(stream):
        persons = []
        if not 20 <= i < 35:  # person 1 leaves for 0.5 s, then comes back
            persons.append(k.persons[0])
        if 10 <= i < 45:  # person 2 enters, later leaves; 30 px to the right
            persons.append(Person2D(2, k.persons[0].uv + [30.0, 0.0], k.persons[0].score))
        out = papt.step(f, Keypoints2D(f.stamp_ns, persons))
        outs.append(out)
        seen2 += any(p.person_id == 2 for p in out.persons)
        assert {p.person_id for p in out.persons} == {p.track_id for p in persons}
    assert seen2 == 35
    assert outs[39].joint(RIGHT_WRIST, 1) is None  # history restarted after the gap
    assert outs[40].joint(RIGHT_WRIST, 1) is not None  # refit after spline_min_n (6) frames
    assert 2 not in papt.tracks and 1 in papt.tracks  # person 2 expired
    assert papt.skip_counts == {}


def test_bench_papt_frame_quick():
    r = bench_papt_frame(BenchContext(quick=True))
    assert {"p50_ms", "p95_ms", "p99_ms", "n"} <= set(r) and r["candidates_per_frame"] > 0


def test_duplicate_track_id_keeps_first():
    stream = synthetic_stream(8)
    papt = Papt(PerceptionConfig(), stream[0][0].stamp_ns)
    for f, k in stream:
        p = k.persons[0]
        out = papt.step(f, Keypoints2D(f.stamp_ns, [p, Person2D(1, p.uv + 50.0, p.score)]))
        assert len(out.persons) == 1 and out.rejected == {"duplicate_track_id": 1}
    assert out.joint(RIGHT_WRIST) is not None


def test_track_unswap_and_3d_gate():
    from dodgelab.perception.papt import _Track
    from dodgelab.types import LEFT_WRIST, RIGHT_WRIST

    cfg = PerceptionConfig()
    tr = _Track(cfg)
    L, R = np.array([3.0, 0.3, 1.2]), np.array([3.0, -0.3, 1.2])
    assert tr.consistent(LEFT_WRIST, 0.0, L, cfg) and tr.consistent(RIGHT_WRIST, 0.0, R, cfg)
    joints = np.zeros((17, 3))
    joints[LEFT_WRIST], joints[RIGHT_WRIST] = R + 0.01, L - 0.01  # the detector swapped them
    valid = np.zeros(17, bool)
    valid[[LEFT_WRIST, RIGHT_WRIST]] = True
    assert tr.unswap(joints, valid) == "lr_swap_fixed"
    np.testing.assert_allclose(joints[LEFT_WRIST], L - 0.01)
    # a plausible small move is not a swap
    joints[LEFT_WRIST], joints[RIGHT_WRIST] = L + 0.05, R - 0.05
    assert tr.unswap(joints, valid) is None
    # the 3D gate: farther than floor + speed * dt from the last point is rejected ...
    dt = 1 / 30
    lim = cfg.gate_floor_m + cfg.gate_speed_mps * dt
    assert tr.consistent(RIGHT_WRIST, dt, R + [0, lim * 0.95, 0], cfg)
    far = R + [0, 3.0, 0]  # 3 m away: no hand gets there in a few frames
    assert not tr.consistent(RIGHT_WRIST, 2 * dt, far, cfg)
    # ... until it persists: then the history restarts at the new place
    ok = [tr.consistent(RIGHT_WRIST, (3 + k) * dt, far, cfg)
          for k in range(cfg.depth_temporal_max_rejects + 1)]
    # rejected max_rejects times in all (one above, max - 1 here), then accepted
    assert ok.index(True) == cfg.depth_temporal_max_rejects - 1 and all(
        ok[cfg.depth_temporal_max_rejects - 1:])
    assert not tr.t_hist[RIGHT_WRIST]  # the history restarted


def test_jerk_penalty_large_smoothing_is_least_squares_quadratic():
    y = np.sin(8 * T_N) + RNG.normal(0, 0.02, T_N.size)
    sp = SmoothingSpline.fit(T_N, y, 10.0, penalty="jerk")
    tg = np.linspace(T_N[0], T_N[-1], 41)
    np.testing.assert_allclose(sp(tg)[:, 0], np.polyval(np.polyfit(T_N, y, 2), tg), atol=1e-9)
    np.testing.assert_allclose(sp(tg, 3)[:, 0], 0.0, atol=1e-6)


def test_jerk_penalty_matches_a_dense_penalised_solve():
    """min |y - X theta|^2 + lam * integral(f'''^2), the integral by a fine midpoint rule
    on the truncated-power basis, solved densely; the spline fitted to that RSS agrees."""
    from dodgelab.perception.spline import _basis

    y = np.sin(8 * T_N) + RNG.normal(0, 0.02, T_N.size)
    t0, T = T_N[0], T_N[-1] - T_N[0]
    tau = (T_N - t0) / T
    kappa = tau[2:-2]
    X = _basis(tau, kappa, 0)
    g = (np.arange(20000) + 0.5) / 20000
    B3 = _basis(g, kappa, 3)
    P = B3.T @ B3 / len(g)
    for lam in (1e-5, 1e-3):
        theta = np.linalg.solve(X.T @ X + lam * P, X.T @ y)
        rss = float(((X @ theta - y) ** 2).sum())
        sp = SmoothingSpline.fit(T_N, y, rss, penalty="jerk")
        tg = np.linspace(T_N[0], T_N[-1], 41)
        ref = _basis((tg - t0) / T, kappa, 0) @ theta
        np.testing.assert_allclose(sp(tg)[:, 0], ref, atol=1e-6)
    with pytest.raises(ValueError, match="penalty"):
        SmoothingSpline.fit(T_N, y, 1.0, penalty="l2")


def test_swap_with_one_wrist_hidden_is_not_the_wrist():
    """The right wrist is hidden for a frame, then the detector swaps left and right while
    the left one is hidden: the right wrist's keypoint (and depth) is the left hand's,
    1 m away. Two frames after its last point the speed bound (floor + 18 m/s x 2/30 s)
    lets it through, and the resting wrist's velocity would jump; the point is near the
    left wrist's last point, so it is the other hand and is rejected."""

    stream = synthetic_stream(30)

    def edit(i: int, swap: bool) -> None:
        p = stream[i][1].persons[0]
        uv, score = p.uv.copy(), p.score.copy()
        if swap:
            uv[[LEFT_WRIST, RIGHT_WRIST]] = uv[[RIGHT_WRIST, LEFT_WRIST]]
            score[LEFT_WRIST] = 0.1
        else:
            score[RIGHT_WRIST] = 0.1
        kp = Keypoints2D(stream[i][1].stamp_ns, [Person2D(1, uv, score)])
        stream[i] = (dataclasses.replace(stream[i][0], keypoints=kp), kp)

    edit(20, swap=False)  # the wrist rests until t1 = 1 s: frames 20, 21 are 0.67, 0.7 s
    edit(21, swap=True)
    cfg = PerceptionConfig()
    t0 = stream[0][0].stamp_ns

    def run() -> list:
        papt = Papt(cfg, t0)
        return [papt.step(f, k) for f, k in stream]

    outs = run()
    J = outs[19].persons[0].joints
    gap = np.linalg.norm(J[RIGHT_WRIST] - J[LEFT_WRIST])
    assert cfg.gate_floor_m < gap < cfg.gate_floor_m + cfg.gate_speed_mps * 2 / 30
    assert outs[21].rejected == {"other_hand": 1, "low_score": 1}
    assert outs[21].joint(RIGHT_WRIST) is None
    for i in range(22, 30):
        assert np.linalg.norm(outs[i].joint(RIGHT_WRIST).v) < 0.05  # at rest
    # without the rule the swapped point is taken, and the resting wrist "moves" at m/s
    cfg = dataclasses.replace(cfg, other_hand_ratio=0.0)
    old = run()
    assert old[21].joint(RIGHT_WRIST) is not None and "spatial_jump" not in old[21].rejected
    assert np.linalg.norm(old[21].joint(RIGHT_WRIST).v) > 2.0


def test_other_hand_rule_spares_a_hand_sweeping_past_the_other():
    """A sidearm throw sweeps the throwing hand across the body: at 8 m/s it lands next to
    the other wrist's last point, but where its own track predicts it, so it is kept; the
    same point from a resting wrist is the other hand."""
    from dodgelab.perception.papt import _Track

    cfg = PerceptionConfig()
    dt = 1 / 30
    valid = np.zeros(17, bool)
    valid[RIGHT_WRIST] = True  # the left wrist unseen this frame
    L = np.array([3.0, 0.3, 1.2])
    tr = _Track(cfg)
    R0 = L - [0.0, 8.0 * dt, 0.0]  # 8 m/s towards the other hand, one frame short of it
    tr.last_pt[LEFT_WRIST] = (0.0, L)
    tr.last_pt[RIGHT_WRIST] = (0.0, R0)
    tr.last_kin[RIGHT_WRIST] = (0.0, R0, np.array([0.0, 8.0, 0.0]))
    p = L + [0.0, 0.02, 0.0]
    assert np.linalg.norm(p - R0) > cfg.gate_floor_m  # far from its own last point ...
    assert not tr.other_hand(RIGHT_WRIST, dt, p, valid, cfg)  # ... but where it is heading
    # the resting wrist 1 m away: the point at the other hand is rejected
    tr = _Track(cfg)
    tr.last_pt[LEFT_WRIST] = (0.0, L)
    tr.last_pt[RIGHT_WRIST] = (0.0, L - [0.0, 1.0, 0.0])
    assert tr.other_hand(RIGHT_WRIST, dt, L + [0.0, 0.02, 0.0], valid, cfg)
    # ... but not when the other wrist is seen too (unswap's case) or its point is old
    both = valid.copy()
    both[LEFT_WRIST] = True
    assert not tr.other_hand(RIGHT_WRIST, dt, L, both, cfg)
    tr.last_pt[LEFT_WRIST] = (-1.0, L)
    assert not tr.other_hand(RIGHT_WRIST, dt, L, valid, cfg)
