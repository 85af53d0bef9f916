"""Benchmark ``sweep_throughput``: replays per second with 1 and 2 workers, Dask and local.

The smoke sample logs × a small ``threat.alpha`` grid run through :func:`run_sweep`
on a ``LocalCluster`` of 1, then 2 worker processes (one thread each, the runner's
worker environment). Cluster start-up and the first imports on every worker are
excluded (the cluster is started and warmed first); the clock runs from submitting the
grid to the last result on disk. Figures: ``trials_per_s_1w``, ``trials_per_s_2w`` and
their ratio, plus p50/p95 of the per-task time with one worker (the gaps between
completions). The same grid then runs on the local executor (``--executor local``,
warm spawned workers, start-up included: what a user waits for):
``local_trials_per_s_1w`` (in-process), ``local_trials_per_s_2w`` and
``local_ratio_2w_1w`` (target ≥ 1.8 on 2 cores), with the CPU seconds the two
workers spent (``local_cpu_s_2w``, start-up included) beside the in-process CPU
(``local_cpu_s_1w``).
"""

from __future__ import annotations

import os
import shutil
import time
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the pool's workers)."""
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def _skip(why: str) -> dict[str, Any]:
    return {"skipped": why, "p50_ms": None, "p95_ms": None, "n": 0}


@benchmark("sweep_throughput")
def sweep_throughput(ctx: BenchContext) -> dict[str, Any]:
    """Trials/s of a sweep with 1 and 2 workers (Dask, then local) on the smoke logs."""
    from dodgelab.runner import WORKER_ENV, dask_available, warm_worker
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
                          dashboard_address=None, env=dict(WORKER_ENV)) as cluster, \
                Client(cluster) as client:
            client.run(warm_worker)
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
    for workers in (1, 2):
        scratch = ctx.scratch / f"sweep-local-{workers}w"
        shutil.rmtree(scratch, ignore_errors=True)
        c0 = _cpu()
        t0 = time.perf_counter()
        res = run_sweep(logs, [f"threat.alpha={alphas}"], ["uad"], scratch, executor="local",
                        jobs=workers)
        out[f"local_trials_per_s_{workers}w"] = res.ran / (time.perf_counter() - t0)
        out[f"local_cpu_s_{workers}w"] = _cpu() - c0
        out["failed"] += res.failed
    out["local_ratio_2w_1w"] = out["local_trials_per_s_2w"] / out["local_trials_per_s_1w"]
    ms = np.asarray(gaps_1w) * 1e3
    out.update({"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
                "n": int(ms.size)})
    return out
