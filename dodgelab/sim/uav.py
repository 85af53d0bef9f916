"""A small, deterministic UAV model that tracks a planned trajectory.

State: position p, velocity v and the current acceleration a (3-vectors). The
controller asks for ``a_cmd = a_ref + k_p (p_ref − p) + k_d (v_ref − v)``, clipped to the
acceleration limit; the vehicle responds with a first-order lag
``ȧ = (a_cmd − a) / τ`` (attitude and thrust cannot change instantly), and speed is
clipped to the speed limit. Fixed-step semi-implicit Euler: same inputs, same bytes.
Defaults (``SimConfig``) are ``assumed``, each with its reason in ``config.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dodgelab.config import SimConfig


def _norm3(x: np.ndarray) -> float:
    """‖x‖ of a 3-vector written out (numpy's norm of a vector calls BLAS, whose kernel,
    picked per CPU, rounds differently: the replay must give the same bits everywhere)."""
    a, b, c = np.asarray(x, dtype=float).reshape(3).tolist()
    return math.sqrt(a * a + b * b + c * c)


#: reference(t) -> (p_ref, v_ref, a_ref)
Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class UavModel:
    """Point-mass UAV with acceleration/speed limits and a first-order response lag."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    config: SimConfig

    @property
    def gains(self) -> tuple[float, float]:
        """PD gains: critically damped at a bandwidth of 1/(3τ) so the lag stays stable."""
        wn = 1.0 / (3.0 * self.config.uav_lag_s)
        return wn * wn, 2.0 * wn

    def step(self, dt: float, p_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray) -> None:
        """Advance the state by ``dt`` seconds towards the reference."""
        kp, kd = self.gains
        a_cmd = a_ref + kp * (p_ref - self.p) + kd * (v_ref - self.v)
        n = _norm3(a_cmd)
        if n > self.config.uav_a_max:
            a_cmd = a_cmd * (self.config.uav_a_max / n)
        tau = self.config.uav_lag_s
        alpha = dt / (tau + dt) if tau > 0 else 1.0
        self.a = self.a + alpha * (a_cmd - self.a)
        self.v = self.v + self.a * dt
        s = _norm3(self.v)
        if s > self.config.uav_v_max:
            self.v = self.v * (self.config.uav_v_max / s)
        self.p = self.p + self.v * dt

    def run(self, t0: float, t1: float, reference: Reference, dt: float | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simulate from ``t0`` to exactly ``t1``: whole steps of ``dt`` and one final partial
        step for the remainder, so consecutive calls add up to the replay clock.

        Returns (t (N,), p (N,3), v (N,3)) after each step; N = 0 when t1 <= t0.
        """
        dt = dt or self.config.sim_dt_s
        span = t1 - t0
        if span <= 1e-12:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        n_full = int(np.floor(span / dt + 1e-9))
        steps = [dt] * n_full
        rem = span - n_full * dt
        if rem > 1e-9:
            steps.append(rem)
        ts = np.array([t0 + dt * (i + 1) if i < n_full else t1 for i in range(len(steps))])
        P = np.empty((len(steps), 3))
        V = np.empty((len(steps), 3))
        # a reference with ``batch(ts) -> (P, V, A)`` (the same values as one call per
        # step) is evaluated once for the whole run: it never depends on the state
        batch = getattr(reference, "batch", None)
        refs = batch(ts) if callable(batch) else None
        for i, h in enumerate(steps):
            if refs is not None:
                pr, vr, ar = refs[0][i], refs[1][i], refs[2][i]
            else:
                pr, vr, ar = reference(float(ts[i]))
            self.step(h, pr, vr, ar)
            P[i] = self.p
            V[i] = self.v
        return ts, P, V
