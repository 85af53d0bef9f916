"""The ballistic model of a thrown projectile (§III-A-2, eq. 2) and its survival time T_s.

Eq. 2: released at ``t_L`` with position ``p0 = p_key(t_L)`` and velocity ``v0``, the
projectile is at ``p_pro(θ) = p0 + v0 θ + g θ² / 2`` (``g = [0, 0, -g]``) θ seconds
later, with velocity ``v_pro(θ) = v0 + g θ``. This module is the one place the model is
written; the compiled cost kernels (``planning/kernels.py``, ``planning/costs.py``,
``threat/ivory.py``) inline it for speed, cite it, and ``tests/test_ballistic.py`` checks
that they agree with it.
"""

from __future__ import annotations

import numpy as np


def predict(p0: np.ndarray, v0: np.ndarray, t: np.ndarray | float, g: float = 9.81) -> np.ndarray:
    """Eq. 2 position p_pro(t) = p0 + v0 t + g t^2 / 2, ``g = [0, 0, -g]``; t since release.

    ``p0, v0`` (..., 3) and ``t`` broadcast against ``p0[..., 0]``; returns (..., 3).
    """
    p0, v0 = np.asarray(p0, float), np.asarray(v0, float)
    t = np.asarray(t, float)[..., None]
    p = p0 + v0 * t
    tz = t[..., 0]
    p[..., 2] -= 0.5 * g * tz * tz
    return p


def predict_velocity(v0: np.ndarray, t: np.ndarray | float, g: float = 9.81) -> np.ndarray:
    """Eq. 2 velocity v_pro(t) = v0 + g t (broadcast as in :func:`predict`)."""
    v0 = np.asarray(v0, float)
    t = np.asarray(t, float)[..., None]
    v = np.broadcast_to(v0, np.broadcast_shapes(v0.shape, t.shape)).copy()
    v[..., 2] -= g * t[..., 0]
    return v


def survival_time(
    p0: np.ndarray, v0: np.ndarray, floor_z: float, g: float = 9.81, horizon: float = 2.0
) -> np.ndarray:
    """T_s: time from release until eq. 2 reaches ``z = floor_z``, capped at ``horizon``.

    Closed form: the later root of z0 + vz t - g t^2/2 = floor_z. Already below the floor
    gives 0. Vectorised over leading axes of ``p0, v0`` (..., 3).
    """
    p0, v0 = np.asarray(p0, float), np.asarray(v0, float)
    h = p0[..., 2] - floor_z
    vz = v0[..., 2]
    if g > 0:
        with np.errstate(invalid="ignore"):
            ts = (vz + np.sqrt(np.maximum(vz * vz + 2.0 * g * h, 0.0))) / g
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.where(vz < 0, -h / vz, np.inf)
    ts = np.where(h < 0, 0.0, ts)
    return np.minimum(ts, horizon)
