"""Projectile physics: gravity plus quadratic drag, aiming, closed forms (pure functions).

Flight obeys ``a = g - k |v - w| (v - w)`` with ``k = rho Cd A / (2 m)`` and an optional
wind ``w``. Integration is fixed-step RK4 (1 ms by default: the local error is far
below a millimetre over a 2 s flight), sampled at any time by cubic Hermite
interpolation between steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Standard gravity (m/s^2), world Z up.
G = 9.81
GRAVITY = np.array([0.0, 0.0, -G])
#: Air density at 20 degC, sea level (kg/m^3).
RHO_AIR = 1.204


@dataclass(frozen=True)
class Projectile:
    """A thrown object: mass (kg), diameter (m), drag coefficient, render colour (RGB 0-1)."""

    name: str
    mass_kg: float
    diameter_m: float
    cd: float
    color: tuple[float, float, float]

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m

    @property
    def k(self) -> float:
        """Quadratic drag constant k = rho Cd A / (2 m) (1/m)."""
        area = np.pi * self.radius_m**2
        return float(RHO_AIR * self.cd * area / (2.0 * self.mass_kg))


#: The paper's six projectiles (§IV-D-2). Physical constants: tennis ball per ITF
#: (57 g, 67 mm, Cd ~0.55); the others are effective spheres of typical size/mass.
PROJECTILES: dict[str, Projectile] = {
    "tennis_ball": Projectile("tennis_ball", 0.057, 0.067, 0.55, (0.80, 0.90, 0.20)),
    "printed_part": Projectile("printed_part", 0.030, 0.050, 0.80, (0.95, 0.45, 0.10)),
    "bottle": Projectile("bottle", 0.060, 0.075, 0.90, (0.55, 0.75, 0.95)),
    "plush_toy": Projectile("plush_toy", 0.080, 0.140, 0.90, (0.90, 0.40, 0.60)),
    "football": Projectile("football", 0.430, 0.220, 0.25, (0.95, 0.95, 0.95)),
    "slipper": Projectile("slipper", 0.120, 0.130, 1.00, (0.20, 0.30, 0.70)),
}


def accel(v: np.ndarray, k: float, wind: np.ndarray | None = None) -> np.ndarray:
    """Acceleration ``g - k |v_rel| v_rel`` for velocities ``v`` (..., 3)."""
    vr = v if wind is None else v - wind
    speed = np.linalg.norm(vr, axis=-1, keepdims=True)
    return GRAVITY - k * speed * vr


def closed_form(p0: np.ndarray, v0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drag-free flight: positions and velocities (N, 3) at times ``t`` (N,) after release."""
    t = np.asarray(t, float)[:, None]
    return p0 + v0 * t + 0.5 * GRAVITY * t**2, v0 + GRAVITY * t


def _rk4_one(p: list[float], v: list[float], k: float, n: int, h: float,
             w: tuple[float, float, float], path: bool = True
             ) -> tuple[list[list[float]], list[list[float]]]:
    """Scalar RK4 of one flight (plain floats: far faster than numpy for 3-vectors).

    Returns every step's position and velocity, or only the last ones with ``path=False``.
    """
    from math import sqrt

    px, py, pz = p
    vx, vy, vz = v
    wx, wy, wz = w
    g = G
    P = [[px, py, pz]]
    V = [[vx, vy, vz]]

    # acc(u) = (-s r_x, -s r_y, -g - s r_z) with r = u - w, s = k |r|; written out four
    # times (a local function call per stage costs more than the arithmetic)
    hh = 0.5 * h
    for _ in range(n):
        rx, ry, rz = vx - wx, vy - wy, vz - wz
        s = k * sqrt(rx * rx + ry * ry + rz * rz)
        a1x, a1y, a1z = -s * rx, -s * ry, -g - s * rz
        v2x, v2y, v2z = vx + hh * a1x, vy + hh * a1y, vz + hh * a1z
        rx, ry, rz = v2x - wx, v2y - wy, v2z - wz
        s = k * sqrt(rx * rx + ry * ry + rz * rz)
        a2x, a2y, a2z = -s * rx, -s * ry, -g - s * rz
        v3x, v3y, v3z = vx + hh * a2x, vy + hh * a2y, vz + hh * a2z
        rx, ry, rz = v3x - wx, v3y - wy, v3z - wz
        s = k * sqrt(rx * rx + ry * ry + rz * rz)
        a3x, a3y, a3z = -s * rx, -s * ry, -g - s * rz
        v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
        rx, ry, rz = v4x - wx, v4y - wy, v4z - wz
        s = k * sqrt(rx * rx + ry * ry + rz * rz)
        a4x, a4y, a4z = -s * rx, -s * ry, -g - s * rz
        px += h * (vx + 2 * v2x + 2 * v3x + v4x) / 6.0
        py += h * (vy + 2 * v2y + 2 * v3y + v4y) / 6.0
        pz += h * (vz + 2 * v2z + 2 * v3z + v4z) / 6.0
        vx += h * (a1x + 2 * a2x + 2 * a3x + a4x) / 6.0
        vy += h * (a1y + 2 * a2y + 2 * a3y + a4y) / 6.0
        vz += h * (a1z + 2 * a2z + 2 * a3z + a4z) / 6.0
        if path:
            P.append([px, py, pz])
            V.append([vx, vy, vz])
    return (P, V) if path else ([[px, py, pz]], [[vx, vy, vz]])


def integrate(p0: np.ndarray, v0: np.ndarray, k: float, t_end: float, dt: float = 1e-3,
              wind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RK4 from release to ``t_end``: grid times (N,), positions and velocities (N, 3).

    ``p0``/``v0`` may carry a leading batch dimension (B, 3); outputs are then (N, B, 3).
    """
    n = max(1, int(np.ceil(t_end / dt - 1e-9)))
    ts = np.arange(n + 1) * dt
    w = (0.0, 0.0, 0.0) if wind is None else tuple(float(x) for x in wind)
    p0 = np.asarray(p0, float)
    v0 = np.asarray(v0, float)
    if p0.ndim == 1:
        P, V = _rk4_one(p0.tolist(), v0.tolist(), float(k), n, float(dt), w)
        return ts, np.array(P), np.array(V)
    outs = [_rk4_one(a.tolist(), b.tolist(), float(k), n, float(dt), w)
            for a, b in zip(p0, v0, strict=True)]
    return ts, np.stack([np.array(o[0]) for o in outs], 1), np.stack([np.array(o[1]) for o in outs], 1)  # noqa: E501


def end_position(p0: np.ndarray, v0: np.ndarray, k: float, t_end: float, dt: float = 1e-3,
                 wind: np.ndarray | None = None) -> np.ndarray:
    """Position at the end of :func:`integrate`'s flight (the same steps, no path kept)."""
    n = max(1, int(np.ceil(t_end / dt - 1e-9)))
    w = (0.0, 0.0, 0.0) if wind is None else tuple(float(x) for x in wind)
    P, _ = _rk4_one(np.asarray(p0, float).tolist(), np.asarray(v0, float).tolist(), float(k),
                    n, float(dt), w, path=False)
    return np.array(P[0])


def hermite(ts: np.ndarray, P: np.ndarray, V: np.ndarray,
            t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite interpolation of a sampled flight at times ``t`` (clamped to the grid)."""
    t = np.clip(np.asarray(t, float), ts[0], ts[-1])
    dt = ts[1] - ts[0] if len(ts) > 1 else 1.0
    i = np.minimum(((t - ts[0]) / dt).astype(int), len(ts) - 2) if len(ts) > 1 else \
        np.zeros(t.shape, int)
    if len(ts) == 1:
        return np.repeat(P[:1], len(t), 0), np.repeat(V[:1], len(t), 0)
    s = ((t - ts[i]) / dt)[:, None]
    p0, p1, m0, m1 = P[i], P[i + 1], V[i] * dt, V[i + 1] * dt
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    pos = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    d00 = 6 * s**2 - 6 * s
    d10 = 3 * s**2 - 4 * s + 1
    d01 = -6 * s**2 + 6 * s
    d11 = 3 * s**2 - 2 * s
    vel = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / dt
    return pos, vel


def shoot(p0: np.ndarray, target: np.ndarray, T: float, k: float,
          wind: np.ndarray | None = None, iters: int = 8, dt: float = 1e-3) -> np.ndarray:
    """Release velocity that takes the projectile from ``p0`` to ``target`` in ``T`` seconds.

    Drag-free closed form as the first guess, then Newton steps on the RK4 flight with a
    finite-difference Jacobian (the four flights are integrated as one batch).
    """
    p0 = np.asarray(p0, float)
    target = np.asarray(target, float)
    v = (target - p0 - 0.5 * GRAVITY * T**2) / T
    if k == 0.0 and wind is None:
        return v
    eps = 1e-3
    batch = np.stack([v, v + [eps, 0, 0], v + [0, eps, 0], v + [0, 0, eps]])
    end = np.stack([end_position(p0, b, k, T, dt, wind) for b in batch])
    J = ((end[1:] - end[0]) / eps).T  # d(end)/d(v0), nearly constant: chord Newton
    r = target - end[0]
    for _ in range(iters):
        if np.linalg.norm(r) < 1e-6:
            break
        v = v + np.linalg.solve(J, r)
        r = target - end_position(p0, v, k, T, dt, wind)
    return v


def time_for_speed(p0: np.ndarray, target: np.ndarray, speed: float, k: float,
                   wind: np.ndarray | None = None) -> float:
    """Flight time of the direct (low) throw that reaches ``target`` at release ``speed``.

    Raises ``ValueError`` if the target is out of reach at that speed.
    """
    def sp(T: float) -> float:
        return float(np.linalg.norm(shoot(p0, target, T, k, wind, iters=4, dt=4e-3)))

    dist = float(np.linalg.norm(np.asarray(target) - p0))
    Ts = np.linspace(0.05, 3.0, 60) * max(dist, 0.5) / 4.0 + 0.02
    speeds = np.array([sp(T) for T in Ts])
    i_min = int(np.argmin(speeds))
    if speeds[i_min] > speed:
        raise ValueError(f"target {dist:.2f} m away is out of reach at {speed:.2f} m/s "
                         f"(needs >= {speeds[i_min]:.2f} m/s)")
    lo, hi = 0.0 + Ts[0], Ts[i_min]  # speed decreases from lo to hi on the direct branch
    if speeds[0] < speed:
        return float(Ts[0])
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if sp(mid) > speed:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def floor_time(ts: np.ndarray, P: np.ndarray, radius: float, floor_z: float = 0.0) -> float:
    """First time the sampled flight touches the floor (``inf`` if it does not)."""
    z = P[:, 2] - radius - floor_z
    below = np.nonzero(z <= 0)[0]
    if len(below) == 0:
        return float("inf")
    j = int(below[0])
    if j == 0:
        return float(ts[0])
    z0, z1 = z[j - 1], z[j]
    return float(ts[j - 1] + (ts[j] - ts[j - 1]) * z0 / (z0 - z1))
