"""Benchmark ``grid_subset``: 16 trials of the ``grid`` suite × 4 planners, projected to
the whole grid (2 trials with ``--quick``).

The trials are spread evenly over the suite (seed 1), synthesised into the scratch
folder (timed apart) and replayed in-process with ``uad``, ``uad-notemporal``,
``uad-nospatial`` and ``hover`` the way the runner replays them (one perception pass
per trial shared by the four, :class:`dodgelab.sim.replay.PerceptionCache`). The
projection assumes the cores run whole trials in parallel with no overhead: full-grid
minutes = trials × (replay CPU-s per trial) / cores / 60, the same for synthesis. It is
a lower bound for a real sweep (process start-up, imports and writing outputs come on
top).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark

PLANNERS = ("uad", "uad-notemporal", "uad-nospatial", "hover")


@benchmark("grid_subset")
def bench_grid_subset(ctx: BenchContext) -> dict[str, Any]:
    """Replay CPU time per grid trial for the four planners, projected to the full grid."""
    from dodgelab.sim.replay import PerceptionCache, run_replay
    from dodgelab.synth.suites import expand_suite, load_suite, synth_suite

    n_total = len(expand_suite(load_suite("grid"), 1))
    k = 2 if ctx.quick else 16
    only = sorted({int(i) for i in np.linspace(0, n_total - 1, k)})
    out = ctx.scratch / "grid_subset"
    c0 = time.process_time()
    synth_suite("grid", 1, out, only=only)
    synth_cpu = (time.process_time() - c0) / len(only)
    logs = sorted(out.glob("*.mcap"))
    run_replay(logs[0], "uad")  # warm: kernels loaded
    per_trial, walls = [], []
    for log in logs:
        c0 = time.process_time()
        w0 = time.perf_counter()
        cache = PerceptionCache()  # as the runner's task group of one trial
        for p in PLANNERS:
            run_replay(log, p, cache=cache)
        per_trial.append(time.process_time() - c0)
        walls.append((time.perf_counter() - w0) * 1e3)
    cores = max(1, min(2, os.cpu_count() or 1))
    cpu = float(np.mean(per_trial))
    return {"p50_ms": float(np.percentile(walls, 50)), "p95_ms": float(np.percentile(walls, 95)),
            "n": len(logs), "grid_trials": n_total, "cores": cores,
            "replay_cpu_s_per_trial_4_planners": round(cpu, 3),
            "synth_cpu_s_per_trial": round(synth_cpu, 3),
            "projected_replay_min": round(n_total * cpu / cores / 60.0, 1),
            "projected_synth_min": round(n_total * synth_cpu / cores / 60.0, 1)}
