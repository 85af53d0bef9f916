"""Benchmark of the Lu et al. 2022 baseline perception, and its detector's characterisation.

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. ``ball_frame``: one :meth:`BallPerception.step` (detector + depth + 3D-SORT
+ prediction) per 640x480 frame, over a 30-frame approach of a tennis ball from 6 m
to 1 m on a textured background (the tracker is confirmed after three frames, so most
frames run the full pipeline). Also reports the detector alone.

:func:`characterise_detector` measures the detector per frame of a generated suite
against the rendered ball (its visible pixels in the synthetic z-buffer, re-rendered
from the suite's own plan), the way Lu et al. report their detector: recall against
the visible fraction and the distance, false boxes per frame. :func:`recall_table`
makes the README's table; ``python -m dodgelab.bench.baseline SUITE SEED LOG_DIR``
prints it for logs written by ``dodgelab synth --suite SUITE --seed SEED --out LOG_DIR``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from dodgelab.bench import BenchContext, benchmark, time_calls
from dodgelab.config import BaselineConfig
from dodgelab.perception.ball import BallPerception
from dodgelab.perception.ball_detector import (
    LABEL,
    ColourBallDetector,
    box_depth,
    size_consistent,
)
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
    out["label"] = LABEL
    return out


#: A box "finds" the ball when the centroid of the ball's visible pixels lies inside it
#: (grown by this many px: the chroma-blurred rim).
HIT_TOLERANCE_PX = 2.0
FRAC_BINS = ((0.0, 0.0), (1e-9, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 9.0))
DIST_BINS = ((0.0, 2.0), (2.0, 3.0), (3.0, 4.0), (4.0, 5.0), (5.0, 6.0), (6.0, 99.0))


def characterise_detector(suite: str | Path, seed: int, logs: str | Path,
                          cfg: BaselineConfig | None = None) -> list[dict[str, Any]]:
    """One row per camera frame of every trial of ``suite`` (seed ``seed``) in ``logs``:
    the ball's visible pixels ``vis`` and its unoccluded disc area ``full`` (pi (f r)^2
    / (Z^2 - r^2)), ``frac = vis / full``, its camera depth ``Z``, ``flight`` (after the
    release), ``hit`` (a box on it), ``lifted`` (that box also has a valid depth and
    passes the size check), ``fp`` (boxes elsewhere) and ``fp_3d`` (those that pass the
    depth size check too, i.e. reach the tracker)."""
    from dodgelab.log import open_recording
    from dodgelab.log.reader import empty_data
    from dodgelab.synth.record import trial_stamp0
    from dodgelab.synth.scene import SceneRenderer
    from dodgelab.synth.suites import expand_suite, load_suite, synth_config
    from dodgelab.synth.world import plan_trial

    bc = cfg or BaselineConfig()
    det = ColourBallDetector(bc)
    sd = load_suite(suite)
    scfg = synth_config(sd)
    rows: list[dict[str, Any]] = []
    for scn in expand_suite(sd, seed):
        plan = plan_trial(scn, scfg)
        rend = SceneRenderer(plan)
        t0 = trial_stamp0(scn)
        fl = plan.flights[0] if plan.flights else None
        for fr in open_recording(Path(logs) / f"{scn.trial_id}.mcap").iter_frames(
                sink=empty_data()):
            t = (fr.stamp_ns - t0) * 1e-9
            g = rend.geometry(t)
            vis, full, Z, cu, cv = 0, 0.0, float("nan"), float("nan"), float("nan")
            if fl is not None:
                m = g.ids == rend.ball_ids[0]
                vis = int(m.sum())
                R, o = g.T_world_cam[:3, :3], g.T_world_cam[:3, 3]
                Z = float((R.T @ (g.ball_world[0] - o))[2])
                r = fl.projectile.radius_m
                full = math.pi * (scfg.fx * r) ** 2 / (Z * Z - r * r) if r < Z else 0.0
                if vis:
                    ys, xs = np.nonzero(m)
                    cu, cv = float(xs.mean()) + 0.5, float(ys.mean()) + 0.5
            boxes = det(fr.rgb) if fr.rgb is not None else []
            hit = lifted = False
            fp = fp3 = 0
            k = HIT_TOLERANCE_PX
            for b in boxes:
                d = box_depth(fr.depth_m, b, bc) if fr.depth_m is not None else float("nan")
                ok3 = fr.camera is not None and size_consistent(b, d, fr.camera.fx, bc)
                if vis and b.x1 - k <= cu <= b.x2 + k and b.y1 - k <= cv <= b.y2 + k:
                    hit, lifted = True, lifted or ok3
                else:
                    fp += 1
                    fp3 += int(ok3)
            rows.append({"trial": scn.trial_id, "t": round(t, 4), "Z": Z, "vis": vis,
                         "full": full, "frac": vis / full if full > 0 else 0.0,
                         "flight": bool(fl is not None and t >= fl.t_release), "hit": hit,
                         "lifted": lifted, "fp": fp, "fp_3d": fp3})
    return rows


def recall_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: recall (and lifted-to-3D rate) by visible fraction and, for frames with
    >= 50 % visible, by distance; false boxes per frame."""

    def line(name: str, sel: list[dict[str, Any]]) -> str:
        n = len(sel)
        if not n:
            return f"| {name} | 0 | — | — |"
        return (f"| {name} | {n} | {sum(r['hit'] for r in sel) / n:.3f} | "
                f"{sum(r['lifted'] for r in sel) / n:.3f} |")

    out = ["| frames | n | recall | lifted to 3D |", "|---|---|---|---|"]
    for phase, fl in (("in the hand", False), ("in flight", True)):
        ph = [r for r in rows if r["flight"] == fl and r["Z"] == r["Z"] and r["Z"] > 0]
        for lo, hi in FRAC_BINS:
            sel = [r for r in ph if (r["vis"] == 0 if hi == 0.0 else lo <= r["frac"] < hi)]
            label = "nothing visible" if hi == 0.0 else (
                f">= {lo:.0%} visible" if hi > 1 else f"{lo:.0%}–{hi:.0%} visible")
            out.append(line(f"{phase}, {label}", sel))
    vis50 = [r for r in rows if r["frac"] >= 0.5]
    for lo, hi in DIST_BINS:
        out.append(line(f">= 50 % visible, Z {lo:g}–{hi:g} m" if hi < 99 else
                        f">= 50 % visible, Z >= {lo:g} m",
                        [r for r in vis50 if lo <= r["Z"] < hi]))
    out.append(line("all frames with >= 50 % visible", vis50))
    n = max(1, len(rows))
    out.append("")
    out.append(f"False boxes: {sum(r['fp'] for r in rows) / n:.4f} per frame before the depth "
               f"size check, {sum(r['fp_3d'] for r in rows) / n:.4f} after it "
               f"({sum(r['fp_3d'] > 0 for r in rows)} of {len(rows)} frames).")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - a measuring tool
    print(recall_table(characterise_detector(sys.argv[1], int(sys.argv[2]), sys.argv[3])))
