"""A cheap, deterministic stand-in for the sweep worker (importable by spawned workers)."""

from __future__ import annotations

import hashlib
import os
import time
from typing import Any


def fake_runner(task: Any) -> dict[str, Any]:
    """A result-like dict derived only from the task (optional delay: DODGELAB_FAKE_SLEEP)."""
    delay = float(os.environ.get("DODGELAB_FAKE_SLEEP", "0"))
    if delay:
        time.sleep(delay)
    h = int(hashlib.sha256(f"{task.trial}|{task.planner}|{sorted(task.params.items())}"
                           .encode()).hexdigest()[:8], 16)
    d = round((h % 1000) / 1000.0 * 1.2, 6)
    return {"schema": "dodgelab.result/1", "trial": task.trial, "planner": task.planner,
            "seed": task.seed, "config_hash": "fedcba9876543210", "deterministic": True,
            "d_min_m": d, "success": d >= 0.4, "error": None,
            "events": {"release": 2.0, "risk_detected": 1.9},
            "latency_ms": {}, "planner_stats": {"solves": 0, "evaluations": 0, "solve_ms": {}},
            "scoring": {"available": True, "collision_distance_m": 0.4},
            "factors": dict(task.factors), "params": dict(task.params), "key": task.key,
            "pad": "x" * int(os.environ.get("DODGELAB_FAKE_PAD", "0"))}


def worker_settings(_item: Any) -> dict[str, Any]:
    """What a Dask worker runs under: the malloc trim variable and the profiler switch."""
    import dask

    return {"trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
            "profile": dask.config.get("distributed.worker.profile.enabled"),
            "tick": dask.config.get("distributed.admin.tick.interval"),
            "blas": os.environ.get("OPENBLAS_NUM_THREADS")}
