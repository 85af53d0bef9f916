"""Fake, deterministic result dicts (schema dodgelab.result/1) for the report tests."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

EVENTS = ("first_keypoint", "throw_detected", "risk_detected", "plan_start", "release",
          "projectile_first_visible", "projectile_first_detected", "closest_approach")
#: per-arm success probability: the ordering the paper reports
P_SUCCESS = {"uad": 0.92, "uad-nospatial": 0.8, "uad-notemporal": 0.45, "lu2022": 0.6}


def result(trial: str, planner: str, rng: np.random.Generator, factors: dict[str, Any],
           system: str | None = None, scored: bool = True) -> dict[str, Any]:
    """One plausible result; ``system`` None leaves the key out (older engines)."""
    name = system if system and system != "papt-uad" else planner
    ok = bool(rng.random() < P_SUCCESS[name])
    d = float(round(rng.uniform(0.45, 1.2) if ok else rng.uniform(0.05, 0.39), 6))
    release = float(round(2.0 + rng.uniform(0, 0.5), 6))
    ev = dict.fromkeys(EVENTS)
    ev["release"] = release
    ev["first_keypoint"] = 0.1
    if name == "lu2022":
        ev["projectile_first_detected"] = round(release + rng.uniform(0.05, 0.12), 6)
        ev["risk_detected"] = round(ev["projectile_first_detected"] + 0.02, 6)
    else:
        ev["throw_detected"] = round(release - 0.35, 6)
        ev["risk_detected"] = round(release - rng.uniform(0.05, 0.2), 6)
        ev["plan_start"] = round(ev["risk_detected"] + 0.01, 6)
    ev["closest_approach"] = round(release + 0.6, 6)
    r = {"schema": "dodgelab.result/1", "trial": trial, "log": f"{trial}.mcap",
         "planner": planner, "seed": 0, "config_hash": "0123456789abcdef",
         "deterministic": True, "d_min_m": d if scored else None,
         "success": ok if scored else None, "error": None, "events": ev,
         "latency_ms": {"keypoints": {"p50": 20.0, "p95": 20.0, "max": 20.0}},
         "planner_stats": {"solves": 3, "evaluations": 120, "solve_ms": {"p50": 5.0}},
         "scoring": {"available": scored, "reason": None if scored else "no projectile",
                     "collision_distance_m": 0.4},
         "factors": dict(factors)}
    if system is not None:
        r["system"] = system
    return r


def grid_factors() -> list[tuple[str, dict[str, Any]]]:
    """A small grid suite: 2 distances × 2 bands × 3 angles × 3 repeats, varied style."""
    out = []
    hands = itertools.cycle([("right", "visible"), ("right", "hidden"), ("left", "visible"),
                             ("left", "hidden")])
    motions = itertools.cycle(["overhand", "underhand", "sidearm_rl"])
    occl = itertools.cycle(["none", "partial_arm", "full_body"])
    i = 0
    for dist in (3.0, 4.0):
        for band, speed in (("low", 3.2), ("high", 5.3)):
            for ang in (30.0, 0.0, -30.0):
                for _ in range(3):
                    h, w = next(hands)
                    out.append((f"grid-{i:04d}", {
                        "kind": "hover", "distance_m": dist, "speed_band": band,
                        "speed_mps": speed + 0.1 * (i % 3), "angle_deg": ang, "hand": h,
                        "windup": w, "motion": next(motions), "occlusion": next(occl),
                        "lighting": "normal"}))
                    i += 1
    return out


def fake_results(seed: int = 3, unscored: int = 2, with_system: bool = True
                 ) -> list[dict[str, Any]]:
    """Results for uad, uad-notemporal, uad-nospatial and the lu2022 system on the grid."""
    rng = np.random.default_rng(seed)
    res = []
    trials = grid_factors()
    for planner in ("uad", "uad-notemporal", "uad-nospatial"):
        for j, (t, f) in enumerate(trials):
            res.append(result(t, planner, rng, f, "papt-uad" if with_system else None,
                              scored=j >= unscored))
    for t, f in trials:
        res.append(result(t, "lu2022", rng, f, "lu2022"))
    return res
