"""Keypoint depth (window rule, temporal gate) and eq. 1 back-projection."""

from __future__ import annotations

import numpy as np

from dodgelab.perception.depth import (
    NO_VALID_DEPTH,
    OK,
    OUTSIDE_IMAGE,
    TEMPORAL_JUMP,
    UNRELIABLE,
    DepthResult,
    DepthTemporalGate,
    back_project,
    window_depth,
)

K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical -> Z-up world


def _T(t=(1.0, 2.0, 3.0)):
    T = np.eye(4)
    T[:3, :3] = R_WC
    T[:3, 3] = t
    return T


def test_back_project_hand_computed_pinhole():
    # u=420, v=140, d=2: x = (420-320)/500*2 = 0.4, y = (140-240)/400*2 = -0.5, z = 2
    # world = 0.4*(0,-1,0) - 0.5*(0,0,-1) + 2*(1,0,0) + (1,2,3) = (3, 1.6, 3.5)
    p = back_project(420.0, 140.0, 2.0, K, _T())
    np.testing.assert_allclose(p, [3.0, 1.6, 3.5], atol=1e-12)
    # identity pose: the camera-frame point itself
    np.testing.assert_allclose(back_project(420.0, 140.0, 2.0, K, np.eye(4)), [0.4, -0.5, 2.0])


def test_back_project_vectorised_and_skew():
    Ks = K.copy()
    Ks[0, 1] = 3.0  # skew: x = (u - cx - s*y_n) / fx with y_n = (v - cy)/fy
    u = np.array([[100.0, 200.0], [300.0, 640.0]])
    v = np.array([[10.0, 20.0], [30.0, 479.0]])
    d = np.array([[1.0, 2.0], [3.0, 4.0]])
    P = back_project(u, v, d, Ks, np.eye(4))
    assert P.shape == (2, 2, 3)
    yn = (v - 240.0) / 400.0
    xn = (u - 320.0 - 3.0 * yn) / 500.0
    np.testing.assert_allclose(P[..., 0], xn * d)
    np.testing.assert_allclose(P[..., 1], yn * d)
    np.testing.assert_allclose(P[..., 2], d)


def _image(fill=3.0, h=60, w=80):
    return np.full((h, w), fill, np.float32)


def test_window_rejects_injected_outliers():
    rng = np.random.default_rng(3)
    img = np.zeros((60, 80), np.float32)
    img[20:27, 30:37] = 3.0 + rng.normal(0, 0.003, (7, 7))  # the wrist patch, 3 m
    img[20:22, 30:37] = 8.0  # 14 px background wall mixed into the window
    img[26, 30:35] = 0.6  # 5 px foreground (a finger in front)
    img[25, 30:33] = 0.0  # 3 holes
    res = window_depth(img, np.array([[33.2, 22.8]]), window_px=7)
    assert res.valid[0]
    assert abs(res.d[0] - 3.0) < 0.003
    naive = img[20:27, 30:37][img[20:27, 30:37] > 0].mean()
    assert abs(naive - 3.0) > 0.5  # what the rule protects against


def test_window_unreliable_empty_and_outside():
    img = np.zeros((60, 80), np.float32)
    img[30, 40] = 2.0  # 1 valid pixel of 49: below the 25 % fraction
    res = window_depth(img, np.array([[40.0, 30.0], [10.0, 10.0], [-3.0, 5.0], [80.4, 5.0],
                                      [np.nan, 3.0]]))
    assert list(res.reason) == [UNRELIABLE, NO_VALID_DEPTH, OUTSIDE_IMAGE, OUTSIDE_IMAGE,
                                OUTSIDE_IMAGE]
    assert not res.valid.any() and np.isnan(res.d).all()


def test_window_clipped_at_border_and_range():
    img = _image(2.5)
    res = window_depth(img, np.array([[0.0, 0.0], [79.4, 59.4]]))  # corners: 16 of 49 in image
    assert res.valid.all()
    np.testing.assert_allclose(res.d, 2.5, atol=1e-6)
    far = window_depth(_image(12.0), np.array([[40.0, 30.0]]), d_max=10.0)
    assert far.reason[0] == NO_VALID_DEPTH


def test_window_flat_quantised_patch_uses_mad_floor():
    img = _image(3.000)
    img[::2, ::2] = 3.001  # 1 mm quantisation: MAD can be 0 without the floor
    res = window_depth(img, np.array([[40.0, 30.0]]), mad_floor=0.01)
    assert res.reason[0] == OK and abs(res.d[0] - 3.0) < 0.001


def _res(d):
    d = np.atleast_1d(np.asarray(d, float))
    return DepthResult(d, np.isfinite(d), np.where(np.isfinite(d), OK, NO_VALID_DEPTH))


def test_temporal_gate_rejects_jump_then_accepts_new_level():
    g = DepthTemporalGate(1, max_jump_m=0.5, max_rejects=2, max_age_s=0.3)
    seq = [(0.0, 3.0), (0.033, 3.1), (0.067, 5.0), (0.1, 3.15), (0.133, 5.0), (0.167, 5.0),
           (0.2, 5.0), (0.233, 5.05)]
    got = [bool(g.apply(t, _res(d)).valid[0]) for t, d in seq]
    assert got == [True, True, False, True, False, False, True, True]
    r = DepthTemporalGate(1, 0.5, 2, 0.3)
    r.apply(0.0, _res(3.0))
    assert r.apply(0.033, _res(4.0)).reason[0] == TEMPORAL_JUMP
    assert r.apply(1.0, _res(4.0)).valid[0]  # previous valid too old: not compared


def test_window_prefers_the_near_mode_at_a_limb_edge():
    """A 7x7 window half on a wrist at 3.0 m, half on the wall at 5.5 m: the plain rule's
    median sits on whichever mode has more pixels; the near-mode rule returns the wrist."""
    img = np.full((60, 80), 5.5)
    img[:, :38] = 3.0  # the wrist's edge: columns 37..39 of the 7-px window around u=40
    img[:, :37] += 0.002 * np.arange(37)[None, :] % 0.01  # a little texture
    uv = np.array([[40.0, 30.0]])  # window columns 37..43: 1 wrist column, 6 wall
    plain = window_depth(img, uv, window_px=7)
    assert abs(plain.d[0] - 5.5) < 1e-9  # the wall wins by count (the failure)
    uv2 = np.array([[39.0, 30.0]])  # window columns 36..42: 2 wrist columns (14/49 = 29 %)
    near = window_depth(img, uv2, window_px=7, near_gap_m=0.15, near_min_fraction=0.2)
    assert near.valid[0] and abs(near.d[0] - np.mean(img[27:34, 36:38])) < 1e-9
    # the near side below the fraction is treated as the outlier (1 column = 14 %)
    near1 = window_depth(img, uv, window_px=7, near_gap_m=0.15, near_min_fraction=0.2)
    assert abs(near1.d[0] - 5.5) < 1e-9
    # no gap wider than near_gap_m: unchanged (a sloped surface is one mode)
    slope = np.tile(3.0 + 0.01 * np.arange(80), (60, 1))
    a = window_depth(slope, uv2, window_px=7)
    b = window_depth(slope, uv2, window_px=7, near_gap_m=0.15)
    assert a.d[0] == b.d[0]


def test_window_keeps_the_layer_the_track_predicts():
    """A hand 10 cm in front of the wrist covers 4 of the window's 7 rows: the median sits
    on the hand (the failure); with a track hint the layer nearer the hint is kept."""
    img = np.full((60, 80), 2.40)
    img[27:31, :] = 2.30  # rows 27..30 of the window 27..33 around v = 30: 28/49 pixels
    uv = np.array([[40.0, 30.0]])
    plain = window_depth(img, uv, window_px=7)
    assert abs(plain.d[0] - 2.30) < 1e-9
    wrist = window_depth(img, uv, window_px=7, layer_gap_m=0.05, d_hint=np.array([2.41]))
    assert wrist.valid[0] and abs(wrist.d[0] - 2.40) < 1e-9
    hand = window_depth(img, uv, window_px=7, layer_gap_m=0.05, d_hint=np.array([2.32]))
    assert abs(hand.d[0] - 2.30) < 1e-9
    # no hint, the rule off, or a gap below layer_gap_m: the plain rule, bit for bit
    for kw in ({"layer_gap_m": 0.05, "d_hint": np.array([np.nan])},
               {"layer_gap_m": 0.0, "d_hint": np.array([2.41])},
               {"layer_gap_m": 0.15, "d_hint": np.array([2.41])}):
        assert window_depth(img, uv, window_px=7, **kw).d[0] == plain.d[0]
    # a side below near_min_fraction is an outlier, not a layer (7/49 = 14 % < 20 %)
    img2 = np.full((60, 80), 2.40)
    img2[27, :] = 2.30
    one = window_depth(img2, uv, window_px=7, layer_gap_m=0.05, d_hint=np.array([2.31]))
    assert abs(one.d[0] - 2.40) < 1e-9
    # the limb-edge rule comes first: with the wall behind, the hint cannot pick the wall
    img3 = np.full((60, 80), 5.5)
    img3[27:31, :] = 2.40
    edge = window_depth(img3, uv, window_px=7, near_gap_m=0.15, layer_gap_m=0.05,
                        d_hint=np.array([5.5]))
    assert abs(edge.d[0] - 2.40) < 1e-9


def test_temporal_threshold_grows_with_time_since_last_valid_depth():
    """The same 1.0 m change is a jump one frame later but not 0.2 s later (0.5 + 5 dt)."""
    g = DepthTemporalGate(1, max_jump_m=0.5, max_rejects=10, max_age_s=0.3, max_rate_mps=5.0)
    g.apply(0.0, _res(3.0))
    assert g.apply(0.033, _res(4.0)).reason[0] == TEMPORAL_JUMP  # 1.0 > 0.5 + 0.165
    g.apply(0.067, _res(np.nan))  # invalid frames do not refresh the reference
    assert g.apply(0.2, _res(4.0)).valid[0]  # 1.0 <= 0.5 + 5 * 0.2
    # the reference is now 4.0 at t = 0.2: a frame later, 4.6 is a jump, 4.6 at 0.3 is not
    assert not g.apply(0.233, _res(4.7)).valid[0]  # 0.7 > 0.5 + 0.165
    assert g.apply(0.3, _res(4.7)).valid[0]  # 0.7 <= 0.5 + 0.5
