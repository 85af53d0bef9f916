"""Pose interpolation against closed forms."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dodgelab.log.poses import chain_transform, interpolate, make_track, matrix, velocity


def test_linear_position_and_slerp_about_z():
    t = np.arange(0, 11) * 100_000_000  # 10 Hz
    yaw = 0.2 * np.arange(11)  # rad, linear in time
    q = Rotation.from_euler("z", yaw[:, None]).as_quat()
    p = np.stack([t * 1e-9 * 2.0, np.zeros(11), np.ones(11)], axis=1)
    tr = make_track("x", t, p, q)
    tq = np.array([25_000_000, 537_000_000, 999_000_000])
    pi, qi, ok = interpolate(tr, tq)
    assert ok.all()
    np.testing.assert_allclose(pi[:, 0], tq * 1e-9 * 2.0, atol=1e-12)
    yaw_i = Rotation.from_quat(qi).as_euler("zyx")[:, 0]
    np.testing.assert_allclose(yaw_i, 0.2 * tq / 100_000_000, atol=1e-9)


def test_outside_span_and_gap_invalid():
    t = np.array([0, 10, 20, 1000]) * 1_000_000
    tr = make_track("x", t, np.zeros((4, 3)), np.tile([0, 0, 0, 1.0], (4, 1)))
    _, _, ok = interpolate(tr, np.array([-1, 5_000_000, 500_000_000, 2_000_000_000]),
                           max_gap_ns=100_000_000)
    assert ok.tolist() == [False, True, False, False]


def test_sign_flipped_quaternions_interpolate_short_way():
    q0 = Rotation.from_euler("z", 0.1).as_quat()
    q1 = -Rotation.from_euler("z", 0.3).as_quat()  # same rotation, opposite sign
    tr = make_track("x", [0, 10], np.zeros((2, 3)), [q0, q1])
    _, qi, _ = interpolate(tr, np.array([5]))
    assert abs(Rotation.from_quat(qi[0]).as_euler("zyx")[0] - 0.2) < 1e-9


def test_velocity_of_quadratic_track():
    t = np.arange(50) * 10_000_000
    s = t * 1e-9
    p = np.stack([3 * s, s**2, np.zeros_like(s)], axis=1)
    v = velocity(make_track("x", t, p, np.tile([0, 0, 0, 1.0], (50, 1))))
    np.testing.assert_allclose(v[1:-1, 0], 3.0, atol=1e-9)
    np.testing.assert_allclose(v[1:-1, 1], 2 * s[1:-1], atol=1e-9)


def test_chain_transform_composes_to_root():
    T_a_b = matrix(np.array([1.0, 0, 0]), Rotation.from_euler("z", 0.5).as_quat())
    T_b_c = matrix(np.array([0, 2.0, 0]), Rotation.from_euler("x", 0.3).as_quat())
    root, T = chain_transform({"b": ("a", T_a_b), "c": ("b", T_b_c)}, "c")
    assert root == "a"
    np.testing.assert_allclose(T, T_a_b @ T_b_c, atol=1e-12)
