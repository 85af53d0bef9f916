"""Report figures as PNG bytes (matplotlib, Agg canvas, no pyplot state).

Every function takes plain data and returns the bytes of one PNG. Output is
deterministic: a fixed size and dpi, jitter from a seeded generator, and no
``Software``/date metadata in the file, so the same data give the same bytes.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 100
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
          "#7f7f7f", "#bcbd22", "#17becf")
EVENT_LABELS = {
    "first_keypoint": "first keypoint",
    "throw_detected": "throw detected",
    "risk_detected": "risk detected",
    "plan_start": "plan start",
    "release": "release (truth)",
    "projectile_first_visible": "ball visible (truth)",
    "projectile_first_detected": "ball first detected",
    "closest_approach": "closest approach",
}
EVENT_MARKERS = {"first_keypoint": "o", "throw_detected": "s", "risk_detected": "D",
                 "plan_start": "^", "projectile_first_visible": "v",
                 "projectile_first_detected": "P", "closest_approach": "X"}


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _finite(x: Any) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(float(x))


def success_rate_figure(summary: Sequence[dict[str, Any]]) -> bytes:
    """Bars of success rate (%) per arm with Wilson 95 % error bars and k/n labels."""
    n = max(1, len(summary))
    fig = Figure(figsize=(max(5.0, 1.3 * n + 2.0), 3.6))
    ax = fig.add_subplot()
    x = np.arange(len(summary))
    rate = np.array([100 * s["success_rate"] if _finite(s["success_rate"]) else 0.0
                     for s in summary])
    lo = np.array([100 * s["success_ci_low"] if _finite(s["success_ci_low"]) else 0.0
                   for s in summary])
    hi = np.array([100 * s["success_ci_high"] if _finite(s["success_ci_high"]) else 0.0
                   for s in summary])
    ax.bar(x, rate, color=[COLORS[i % len(COLORS)] for i in range(len(summary))], alpha=0.8)
    ax.errorbar(x, rate, yerr=[np.maximum(rate - lo, 0), np.maximum(hi - rate, 0)], fmt="none",
                ecolor="black", capsize=4, lw=1)
    for i, s in enumerate(summary):
        ax.text(i, 2, f"{s['successes']}/{s['trials']}", ha="center", va="bottom", fontsize=8,
                color="white" if rate[i] > 12 else "black")
    ax.set_xticks(x, [s["arm"] for s in summary], rotation=15 if n > 3 else 0, fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate (%)")
    ax.set_title("Dodging success rate (Wilson 95 % interval)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def d_min_figure(groups: Sequence[tuple[str, Sequence[float]]],
                 collision_m: float = 0.4) -> bytes:
    """Box plot plus jittered points of d_min per arm, with the collision distance line."""
    n = max(1, len(groups))
    fig = Figure(figsize=(max(5.0, 1.3 * n + 2.0), 3.6))
    ax = fig.add_subplot()
    data = [np.asarray([v for v in vals if _finite(v)], float) for _, vals in groups]
    pos = np.arange(1, len(groups) + 1)
    nonempty = [i for i, d in enumerate(data) if d.size]
    if nonempty:
        ax.boxplot([data[i] for i in nonempty], positions=pos[nonempty], widths=0.5,
                   showfliers=False, medianprops={"color": "black"})
    rng = np.random.default_rng(7)
    for i, d in enumerate(data):
        jitter = rng.uniform(-0.15, 0.15, d.size)
        ax.scatter(pos[i] + jitter, d, s=12, color=COLORS[i % len(COLORS)], alpha=0.8, zorder=3)
    ax.axhline(collision_m, color="red", ls="--", lw=1)
    ax.text(0.55, collision_m, f" collision < {collision_m:g} m", color="red", va="bottom",
            fontsize=8)
    ax.set_xticks(pos, [g[0] for g in groups], rotation=15 if n > 3 else 0, fontsize=8)
    ax.set_xlim(0.4, len(groups) + 0.6)
    ax.set_ylabel("d_min (m)")
    ax.set_ylim(bottom=0)
    ax.set_title("Minimum UAV–projectile distance per trial", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


@dataclass
class Lane:
    """One system's events in the timeline figure (times in s from the trial start)."""

    label: str
    events: dict[str, float | None]
    success: bool | None = None
    d_min_m: float | None = None


def timeline_figure(trial: str, lanes: Sequence[Lane]) -> bytes:
    """The paper's timeline figure: a horizontal time axis per system with its events."""
    fig = Figure(figsize=(11.0, 1.3 + 1.9 * max(1, len(lanes))))
    ax = fig.add_subplot()
    times = [float(v) for ln in lanes for v in ln.events.values() if _finite(v)]
    t0, t1 = (min(times), max(times)) if times else (0.0, 1.0)
    span = max(t1 - t0, 0.5)
    ax.set_xlim(t0 - 0.08 * span, t1 + 0.12 * span)
    release = next((ln.events.get("release") for ln in lanes
                    if _finite(ln.events.get("release"))), None)
    for i, ln in enumerate(lanes):
        y = len(lanes) - 1 - i
        color = COLORS[i % len(COLORS)]
        ax.hlines(y, t0 - 0.05 * span, t1 + 0.08 * span, color=color, lw=2, alpha=0.6)
        evs = sorted((float(t), k) for k, t in ln.events.items()
                     if _finite(t) and k != "release")
        tier, last_t = 0, -math.inf
        for t, k in evs:
            tier = (tier + 1) % 3 if t - last_t < 0.13 * span else 0
            last_t = t
            mcolor = color
            if k == "closest_approach" and ln.success is not None:
                mcolor = "#2ca02c" if ln.success else "#d62728"
            ax.plot([t], [y], marker=EVENT_MARKERS.get(k, "o"), color=mcolor, ms=8, zorder=3)
            ax.annotate(f"{EVENT_LABELS.get(k, k)}\n{t:.2f} s", (t, y),
                        xytext=(0, 9 + 20 * tier), textcoords="offset points", ha="center",
                        va="bottom", fontsize=7,
                        arrowprops={"arrowstyle": "-", "lw": 0.5, "color": "grey"})
        outcome = {True: "dodged", False: "collision", None: "not scored"}[ln.success]
        dm = f", d_min {ln.d_min_m:.2f} m" if _finite(ln.d_min_m) else ""
        ax.text(t1 + 0.1 * span, y - 0.28, f"{outcome}{dm}", ha="right", fontsize=8,
                color=color)
    if _finite(release):
        ax.axvline(float(release), color="black", ls="--", lw=1)
        ax.text(float(release), -0.55, f"release {float(release):.2f} s", ha="center",
                va="top", fontsize=8)
    ax.set_yticks(range(len(lanes)), [ln.label for ln in reversed(lanes)], fontsize=9)
    ax.set_ylim(-0.8, len(lanes) - 0.1 + 0.35)
    ax.set_xlabel("time since the first recorded stamp (s)")
    ax.set_title(f"Timeline of trial {trial}", fontsize=10)
    for s in ("top", "right", "left"):
        ax.spines[s].set_visible(False)
    fig.tight_layout()
    return _png(fig)


@dataclass
class PathSet:
    """Top-down paths of one arm: flown UAV path, the plans, and its closest approach."""

    label: str
    flown_xy: np.ndarray  # (n, 2)
    plans_xy: list[np.ndarray] = field(default_factory=list)
    closest_xy: np.ndarray | None = None


def paths_figure(trial: str, sets: Sequence[PathSet], projectile_xy: np.ndarray | None = None,
                 recorded_xy: np.ndarray | None = None) -> bytes:
    """Top-down (x–y, world) view of one trial: recorded and flown UAV paths, plans, ball."""
    fig = Figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot()
    if recorded_xy is not None and len(recorded_xy):
        ax.plot(recorded_xy[:, 0], recorded_xy[:, 1], color="grey", lw=3, alpha=0.4,
                marker="s", markevery=[0], ms=7, label="recorded UAV (start ■)")
    if projectile_xy is not None and len(projectile_xy):
        ax.plot(projectile_xy[:, 0], projectile_xy[:, 1], color="black", ls="--", lw=1,
                label="projectile (mocap / truth)")
    for i, s in enumerate(sets):
        c = COLORS[i % len(COLORS)]
        for j, p in enumerate(s.plans_xy):
            if len(p):
                ax.plot(p[:, 0], p[:, 1], color=c, lw=0.6, alpha=0.35,
                        label=f"{s.label} plans" if j == 0 else None)
        if len(s.flown_xy):
            ax.plot(s.flown_xy[:, 0], s.flown_xy[:, 1], color=c, lw=1.8, label=f"{s.label} flown")
            ax.plot(s.flown_xy[-1, 0], s.flown_xy[-1, 1], "o", color=c, ms=5)
        if s.closest_xy is not None:
            ax.plot(s.closest_xy[0], s.closest_xy[1], "X", color=c, ms=9)
    # frame the UAV (flown, plans, recorded); the projectile's long flight is clipped
    pts = [a for s in sets for a in (s.flown_xy, *s.plans_xy) if len(a)]
    if recorded_xy is not None and len(recorded_xy):
        pts.append(recorded_xy)
    if pts:
        xy = np.concatenate(pts)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        c, half = (lo + hi) / 2, float((hi - lo).max()) / 2
        half += max(1.0, 0.6 * half)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title(f"Top-down paths, trial {trial}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _png(fig)
