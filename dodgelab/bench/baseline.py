"""Benchmark of the Lu et al. 2022 baseline perception (issue 6).

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. ``ball_frame``: one :meth:`BallPerception.step` (detector + depth + 3D-SORT
+ prediction) per 640x480 frame, over a 30-frame approach of a tennis ball from 6 m
to 1 m on a textured background (the tracker is confirmed after four frames, so most
frames run the full pipeline). Also reports the detector alone.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from dodgelab.bench import BenchContext, benchmark, time_calls
from dodgelab.config import BaselineConfig
from dodgelab.perception.ball import BallPerception
from dodgelab.types import CameraModel, RgbdFrame

_CAM = CameraModel(640, 480, np.array([[380.0, 0, 320.0], [0, 380.0, 240.0], [0, 0, 1]]))


def approach_frames(n: int = 30, seed: int = 0) -> list[RgbdFrame]:
    """``n`` frames at 30 Hz of a ball flying from 6 m towards the camera (identity pose)."""
    rng = np.random.default_rng(seed)
    lum = cv2.resize(rng.normal(0, 25, (60, 80)).astype(np.float32), (640, 480))
    bg = np.clip(130 + lum[..., None] + rng.normal(0, 4, (480, 640, 3)), 0, 255).astype(np.uint8)
    frames = []
    for k in range(n):
        t = k / 30
        p = np.array([0.2, -0.3 + 1.0 * t, 6.0 - 5.0 * t])
        u, v = 320 + 380 * p[0] / p[2], 240 + 380 * p[1] / p[2]
        r = max(1, int(round(380 * 0.0335 / p[2])))
        rgb = bg.copy()
        cv2.circle(rgb, (int(u), int(v)), r, (204, 230, 51), -1, cv2.LINE_AA)
        depth = np.full((480, 640), 7.0, np.float32)
        cv2.circle(depth, (int(u), int(v)), r, float(p[2]), -1)
        frames.append(RgbdFrame(int(t * 1e9), rgb, depth, _CAM, np.eye(4), index=k))
    return frames


@benchmark("ball_frame")
def bench_ball_frame(ctx: BenchContext) -> dict[str, Any]:
    """Baseline perception per 640x480 frame: colour detector + depth + 3D-SORT + predict."""
    frames = approach_frames()
    cfg = BaselineConfig()
    state = {"bp": BallPerception(cfg, 0), "k": 0, "tracked": 0}

    def run() -> None:
        k = state["k"]
        if k == len(frames):
            state["bp"], k = BallPerception(cfg, 0), 0
        out = state["bp"].step(frames[k], np.zeros(3))
        state["tracked"] += bool(out.tracks)
        state["k"] = k + 1

    out = time_calls(run, n=30 if ctx.quick else 300)
    det = BallPerception(cfg, 0).detector
    d = time_calls(lambda: det(frames[len(frames) // 2].rgb), n=10 if ctx.quick else 100)
    out["detector_p50_ms"] = d["p50_ms"]
    out["tracked_fraction"] = state["tracked"] / max(1, out["n"] + 1)
    out["label"] = "reimplemented from the published description; detector replaced by a " \
                   "colour-and-shape detector"
    return out
