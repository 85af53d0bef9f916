"""Pose tracks: interpolation (linear + slerp) at any stamp, and 4x4 transforms."""

from __future__ import annotations

import math

import numpy as np

from dodgelab.quaternion import quat_to_matrix, slerp
from dodgelab.types import PoseTrack


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`dodgelab.detlinalg.matmul` (fixed summation order, no BLAS), imported at
    first use: numba stays off the start-up path of commands that never chain poses."""
    from dodgelab import detlinalg

    return detlinalg.matmul(a, b)


def matrix(p: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from position and quaternion (xyzw)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.asarray(q_xyzw, float))
    T[:3, 3] = p
    return T


def y_up_to_z_up(p: np.ndarray, q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose in a right-handed Y-up mocap world, in dodgelab's Z-up world.

    The world turns +90 deg about x: ``(x, y, z) -> (x, -z, y)``; the orientation is
    pre-multiplied by that turn, ``q_x(90 deg) * q``, which in closed form is
    ``sqrt(1/2) (x + w, y - z, z + y, w - x)`` for ``q = (x, y, z, w)``.
    """
    p = np.asarray(p, float)
    x, y, z, w = (float(v) for v in q_xyzw)
    a = math.sqrt(0.5)
    return (np.array([p[0], -p[2], p[1]]),
            np.array([a * (x + w), a * (y - z), a * (z + y), a * (w - x)]))


def make_track(name: str, t_ns: list[int] | np.ndarray, p: list | np.ndarray,
               q: list | np.ndarray) -> PoseTrack:
    """A :class:`PoseTrack` sorted by stamp with duplicate stamps removed."""
    t = np.asarray(t_ns, dtype=np.int64)
    P = np.asarray(p, float).reshape(-1, 3)
    Q = np.asarray(q, float).reshape(-1, 4)
    order = np.argsort(t, kind="stable")
    t, P, Q = t[order], P[order], Q[order]
    if len(t):
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, P, Q = t[keep], P[keep], Q[keep]
        n = np.linalg.norm(Q, axis=1, keepdims=True)
        Q = np.where(n > 0, Q / np.where(n > 0, n, 1), np.array([0, 0, 0, 1.0]))
    return PoseTrack(name=name, t_ns=t, p=P, q=Q)


def interpolate(track: PoseTrack, t_ns: np.ndarray | int, max_gap_ns: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (N,3) and quaternion (N,4) at ``t_ns`` by linear + slerp interpolation.

    Returns ``(p, q, valid)``; ``valid`` is False outside the track's span and, with
    ``max_gap_ns``, inside gaps longer than that (values there are still interpolated).
    """
    t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
    n = len(track)
    if n == 0:
        return (np.full((len(t), 3), np.nan), np.tile([0, 0, 0, 1.0], (len(t), 1)),
                np.zeros(len(t), bool))
    if n == 1:
        ok = t == track.t_ns[0]
        return np.tile(track.p[0], (len(t), 1)), np.tile(track.q[0], (len(t), 1)), ok
    i = np.clip(np.searchsorted(track.t_ns, t, side="right") - 1, 0, n - 2)
    t0 = track.t_ns[i]
    t1 = track.t_ns[i + 1]
    w = ((t - t0) / (t1 - t0).astype(float)).clip(0.0, 1.0)
    p = track.p[i] * (1 - w)[:, None] + track.p[i + 1] * w[:, None]
    q = slerp(track.q[i], track.q[i + 1], w)  # q0 (q0^-1 q1)^w, shortest arc
    valid = (t >= track.t_ns[0]) & (t <= track.t_ns[-1])
    if max_gap_ns is not None:
        valid &= (t1 - t0) <= max_gap_ns
    return p, q, valid


def velocity(track: PoseTrack) -> np.ndarray:
    """Velocity (N,3) by central differences on non-uniform stamps (one-sided at ends)."""
    t = track.t_ns.astype(float) * 1e-9
    if len(t) < 2:
        return np.zeros_like(track.p)
    return np.gradient(track.p, t, axis=0)


def chain_transform(edges: dict[str, tuple[str, np.ndarray]], child: str
                    ) -> tuple[str, np.ndarray] | None:
    """Compose static transforms up to the root: returns ``(root, T_root_child)``.

    ``edges`` maps a child frame to ``(parent, T_parent_child)``.
    """
    T = np.eye(4)
    frame = child
    seen = set()
    if child not in edges:
        return None
    while frame in edges and frame not in seen:
        seen.add(frame)
        parent, T_pc = edges[frame]
        T = matmul(T_pc, T)  # fixed summation order (no BLAS: same bits on every CPU)
        frame = parent
    return frame, T
