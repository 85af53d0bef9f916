"""Benchmark ``sweep_throughput``: replays per second with 1 and 2 Dask workers.

The smoke sample logs × a small ``threat.alpha`` grid run through :func:`run_sweep`
on a ``LocalCluster`` of 1, then 2 worker processes (one thread each). Cluster start-up
and the first imports on every worker are excluded (the cluster is started and warmed
first); the clock runs from submitting the grid to the last result on disk. Figures:
``trials_per_s_1w``, ``trials_per_s_2w`` and their ratio (target ≥ 1.7 on 2 cores),
plus p50/p95 of the per-task time with one worker (the gaps between completions).
"""

from __future__ import annotations

import os
import shutil
import time
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark


def _warm() -> bool:
    """Import the replay stack on a worker (so the timed run measures replays only)."""
    import dodgelab.perception.papt  # noqa: F401
    import dodgelab.planning.uad  # noqa: F401
    import dodgelab.sim.replay  # noqa: F401

    return True


def _skip(why: str) -> dict[str, Any]:
    return {"skipped": why, "p50_ms": None, "p95_ms": None, "n": 0}


@benchmark("sweep_throughput")
def sweep_throughput(ctx: BenchContext) -> dict[str, Any]:
    """Trials/s of a sweep with 1 and 2 Dask workers on the smoke logs, and the ratio."""
    from dodgelab.runner import dask_available
    from dodgelab.sweep import run_sweep

    logs = sorted((ctx.sample_logs / "smoke").glob("*.mcap"))
    if not logs:
        return _skip(f"no sample logs under {ctx.sample_logs / 'smoke'} (generate them as "
                     "sample_logs/README.md says)")
    if not dask_available():
        return _skip("dask[distributed] not installed: pip install -e '.[dask]'")
    from distributed import Client, LocalCluster

    alphas = "0.5,1" if ctx.quick else "0.25,0.5,1,2"
    # other load on the machine skews the ratio: report it beside the figures
    out: dict[str, Any] = {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    gaps_1w: list[float] = []
    for workers in (1, 2):
        scratch = ctx.scratch / f"sweep-{workers}w"
        shutil.rmtree(scratch, ignore_errors=True)
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            client.run(_warm)
            stamps: list[float] = []
            t0 = time.perf_counter()
            res = run_sweep(logs, [f"threat.alpha={alphas}"], ["uad"], scratch,
                            executor="dask", scheduler=cluster.scheduler_address,
                            jobs=workers, progress=lambda d, t, s=stamps: s.append(
                                time.perf_counter()))
            wall = time.perf_counter() - t0
        out[f"trials_per_s_{workers}w"] = res.ran / wall
        out[f"wall_s_{workers}w"] = wall
        out["tasks"] = res.total
        out["failed"] = out.get("failed", 0) + res.failed
        if workers == 1:
            gaps_1w = list(np.diff([t0, *stamps[1:]]))
    out["ratio_2w_1w"] = out["trials_per_s_2w"] / out["trials_per_s_1w"]
    ms = np.asarray(gaps_1w) * 1e3
    out.update({"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
                "n": int(ms.size)})
    return out
