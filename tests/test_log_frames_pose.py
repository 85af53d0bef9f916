"""The frame assembler's per-frame camera pose against the numpy pose-track path it
replaces (make_track + interpolate + matrix), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.log.frames import camera_pose
from dodgelab.log.poses import interpolate, make_track, matrix


def _reference(ts, P, Q, stamp, gap):
    tr = make_track("uav", ts, P, Q)
    p, q, ok = interpolate(tr, np.array([stamp]), gap)
    return matrix(p[0], q[0]) if ok[0] else None


@pytest.mark.parametrize("seed", range(6))
def test_bit_identical_to_the_numpy_path(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(300):
        n = int(rng.integers(1, 9))
        ts = np.cumsum(rng.integers(1, 8_000_000, n)).tolist()
        if seed == 5 and n > 2:  # repeated and unordered stamps: the numpy path itself
            ts[1] = ts[0]
            ts[-1], ts[-2] = ts[-2], ts[-1]
        P = [rng.normal(size=3) * 10 ** rng.uniform(-2, 2) for _ in ts]
        Q = [rng.normal(size=4) * 10 ** rng.uniform(-3, 3) for _ in ts]
        if seed == 4:  # nearly equal rotations (the lerp fallback) and opposite signs
            Q = [Q[0] * (1 + 1e-12 * k) * (-1) ** k for k in range(n)]
        stamp = int(rng.integers(ts[0] - 2_000_000, max(ts) + 2_000_000))
        gap = int(rng.choice([3_000_000, 10**9]))
        got, ref = camera_pose(ts, P, Q, stamp, gap), _reference(ts, P, Q, stamp, gap)
        if ref is None:
            assert got is None
        else:
            assert got is not None and got.shape == (4, 4)
            assert got.tobytes() == ref.tobytes()


def test_exact_sample_and_zero_quaternion() -> None:
    ts = [0, 10, 20]
    P = [np.zeros(3), np.ones(3), 2 * np.ones(3)]
    Q = [np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(4), np.array([0.0, 0.0, 1.0, 1.0])]
    for stamp in (0, 5, 10, 15, 20):
        ref = _reference(ts, P, Q, stamp, 100)
        assert camera_pose(ts, P, Q, stamp, 100).tobytes() == ref.tobytes()
    assert camera_pose(ts, P, Q, 21, 100) is None and camera_pose(ts, P, Q, 5, 5) is None
