"""``papt_frame``: one PAPT step after the network (depth, lift, spline, candidates, eq. 2).

The stream is built in memory: a D455-like 640x480 camera at 1.5 m looking along world
+X at a standing COCO-17 figure 4 m away whose right wrist makes an analytic throw
(:func:`throw_wrist`); depth is that figure drawn as small patches over a background
wall. Also used by the tests (``tests/test_papt.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dodgelab.bench import BenchContext, benchmark, time_calls
from dodgelab.config import PerceptionConfig
from dodgelab.perception.papt import Papt
from dodgelab.types import (
    RIGHT_WRIST,
    CameraModel,
    Keypoints2D,
    Person2D,
    RgbdFrame,
)

#: Camera optical axes in the world: x right = -Y, y down = -Z, z forward = +X.
R_WORLD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: Standing figure (world, metres, relative to the feet midpoint), COCO-17 order.
_BODY = np.array([
    [0, 0, 1.62], [0, 0.03, 1.66], [0, -0.03, 1.66], [0, 0.07, 1.63], [0, -0.07, 1.63],
    [0, 0.19, 1.42], [0, -0.19, 1.42], [0, 0.22, 1.15], [0, -0.22, 1.15],
    [0, 0.24, 0.90], [0, -0.24, 0.90], [0, 0.10, 0.92], [0, -0.10, 0.92],
    [0, 0.10, 0.50], [0, -0.10, 0.50], [0, 0.10, 0.08], [0, -0.10, 0.08],
])


@dataclass(frozen=True)
class Throw:
    """Analytic wrist throw along ``u`` from rest at ``p_start``: the speed rises as
    ``V sin^2(pi s / 2T)`` (s = t - t1) to ``V`` at the release ``t1 + T`` and falls back to
    rest at ``t1 + 2T`` (follow-through); the acceleration is ``V pi/(2T) sin(pi s / T)``."""

    t1: float = 1.0
    T: float = 0.12
    V: float = 9.0
    p_start: tuple[float, float, float] = (4.2, -0.30, 1.80)
    u: tuple[float, float, float] = (-0.894427191, 0.0, 0.447213595)  # towards camera, up

    @property
    def t_release(self) -> float:
        return self.t1 + self.T


def throw_wrist(t: np.ndarray, th: Throw = Throw()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World position, velocity and acceleration (each (len(t), 3)) of the throwing wrist."""
    t = np.atleast_1d(np.asarray(t, float))
    u = np.asarray(th.u)
    s = np.clip(t - th.t1, 0.0, 2 * th.T)
    d = th.V * (s / 2 - th.T / (2 * np.pi) * np.sin(np.pi * s / th.T))
    sp = th.V * np.sin(np.pi * s / (2 * th.T)) ** 2
    acc = th.V * np.pi / (2 * th.T) * np.sin(np.pi * s / th.T)
    acc = np.where((t > th.t1) & (t < th.t1 + 2 * th.T), acc, 0.0)
    return (np.asarray(th.p_start) + d[:, None] * u, sp[:, None] * u, acc[:, None] * u)


def make_camera(width: int = 640, height: int = 480) -> CameraModel:
    K = np.array([[379.5, 0.0, 319.9], [0.0, 379.2, 242.0], [0.0, 0.0, 1.0]])
    return CameraModel(width=width, height=height, K=K)


def camera_pose(c: tuple[float, float, float] = (0.0, 0.0, 1.5)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_WORLD_CAM
    T[:3, 3] = c
    return T


def project(
    P: np.ndarray, cam: CameraModel, T_world_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (M, 2) and optical depth (M,) of world points ``P`` (M, 3)."""
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    pc = (P - c) @ R
    uv = (pc[:, :2] / pc[:, 2:3]) @ cam.K[:2, :2].T + cam.K[:2, 2]
    return uv, pc[:, 2]


def synthetic_stream(
    n_frames: int = 60,
    rate_hz: float = 30.0,
    throw: Throw = Throw(),
    t0_ns: int = 1_700_000_000_000_000_000,
    depth_noise_m: float = 0.0,
    pixel_noise: float = 0.0,
    seed: int = 0,
    patch_px: int = 9,
    wall_m: float = 8.0,
) -> list[tuple[RgbdFrame, Keypoints2D]]:
    """Frames with keypoints of one person (track id 1) whose right wrist throws."""
    rng = np.random.default_rng(seed)
    cam = make_camera()
    T = camera_pose()
    feet = np.array([4.2, 0.0, 0.0])
    out = []
    h = patch_px // 2
    for i in range(n_frames):
        t = i / rate_hz
        J = _BODY + feet
        J[RIGHT_WRIST] = throw_wrist(np.array([t]), throw)[0][0]
        uv, z = project(J, cam, T)
        depth = np.full((cam.height, cam.width), wall_m, dtype=np.float32)
        for j in np.argsort(-z):
            u0, v0 = int(round(uv[j, 0])), int(round(uv[j, 1]))
            r0, r1 = max(v0 - h, 0), min(v0 + h + 1, cam.height)
            c0, c1 = max(u0 - h, 0), min(u0 + h + 1, cam.width)
            if r0 < r1 and c0 < c1:
                patch = z[j] + depth_noise_m * rng.standard_normal((r1 - r0, c1 - c0))
                depth[r0:r1, c0:c1] = patch
        uv_obs = uv + pixel_noise * rng.standard_normal(uv.shape)
        stamp = t0_ns + round(t * 1e9)
        kp = Keypoints2D(stamp, [Person2D(1, uv_obs, np.full(17, 0.9))])
        out.append((RgbdFrame(stamp, None, depth, cam, T, kp, i), kp))
    return out


@benchmark("papt_frame")
def bench_papt_frame(ctx: BenchContext) -> dict:
    """p50/p99 of one ``Papt.step`` on a 30 Hz stream with a throw (1 person, 2 wrists)."""
    stream = synthetic_stream(n_frames=60, depth_noise_m=0.01, pixel_noise=0.5)
    cfg = PerceptionConfig()
    t0 = stream[0][0].stamp_ns
    state = {"i": 0, "papt": Papt(cfg, t0), "cands": 0}

    def one() -> None:
        i = state["i"]
        if i == len(stream):
            state["i"], i = 0, 0
            state["papt"] = Papt(cfg, t0)
        frame, kp = stream[i]
        out = state["papt"].step(frame, kp)
        state["cands"] += len(out.candidates)
        state["i"] = i + 1

    n = 300 if ctx.quick else 3000
    res = time_calls(one, n=n, warmup=60)
    res["candidates_per_frame"] = state["cands"] / (n + 60)
    res["target"] = "p50 <= 1 ms, p99 <= 3 ms"
    return res
