"""Benchmark ``sweep_throughput``: replays per second with 1 and 2 workers, Dask and local.

Dask: the smoke sample logs × a small ``threat.alpha`` grid run through :func:`run_sweep`
on a ``LocalCluster`` of 1, then 2 worker processes (one thread each, the runner's
worker environment; with 2, each prefers its own contiguous block of the trial-ordered
tasks, so the 3 trials are perceived 4 times, not 6). Cluster start-up and the first
imports on every worker are excluded (the cluster is started and warmed first); the
clock runs from submitting the grid to the last result on disk. Figures:
``trials_per_s_1w``, ``trials_per_s_2w`` and their ratio, plus p50/p95 of the per-task
time with one worker (the gaps between completions).

Local: what a user waits for. The whole command ``dodgelab sweep LOGS --param
threat.alpha=... --planners uad --jobs N`` runs as a fresh process, start-up, imports
and writing included, with ``--jobs 1`` (everything in that one process: "one") and
``--jobs 2`` (that process plus one worker: forked from it after its first task on
Linux, spawned elsewhere; see :mod:`dodgelab.runner`). ``local_tasks`` replays each
(24; 6 with ``--quick``); figures ``local_wall_s_1w``/``_2w``, the CPU seconds of each
command with its workers (``local_cpu_s_1w``/``_2w``) and ``local_ratio_2w_1w`` = wall
of ``--jobs 1`` / wall of ``--jobs 2`` (target ≥ 1.8 on 2 cores; other load on the
machine lowers it: ``load_avg_1min`` is printed beside it).
"""

from __future__ import annotations

import os
import shutil
import time
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark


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
    # other load on the machine skews the ratios: report it beside the figures
    out: dict[str, Any] = {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    out.update(_local_commands(ctx, logs))
    if not dask_available():
        return {**out, **_skip("the Dask half needs dask[distributed]: pip install -e "
                               "'.[dask]' (the local figures are measured)")}
    from distributed import Client, LocalCluster

    alphas = "0.5,1" if ctx.quick else "0.25,0.5,1,2"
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
    ms = np.asarray(gaps_1w) * 1e3
    out.update({"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
                "n": int(ms.size)})
    return out


def _local_commands(ctx: BenchContext, logs: list) -> dict[str, Any]:
    """The whole ``dodgelab sweep`` command with ``--jobs 1`` and ``--jobs 2`` (see the
    module docstring): wall and CPU seconds, start-up included."""
    import resource
    import subprocess
    import sys
    from pathlib import Path

    import dodgelab

    alphas = "0.5,1" if ctx.quick else "0.25,0.5,0.75,1,1.5,2,3,4"
    env = dict(os.environ)
    here = str(Path(dodgelab.__file__).resolve().parents[1])  # the dodgelab measured here
    env["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [env.get("PYTHONPATH")])])
    out: dict[str, Any] = {}
    for jobs in (1, 2):
        scratch = ctx.scratch / f"sweep-local-{jobs}w"
        shutil.rmtree(scratch, ignore_errors=True)
        cmd = [sys.executable, "-m", "dodgelab.cli", "sweep",
               *(str(Path(p).resolve()) for p in logs), "--param",
               f"threat.alpha={alphas}", "--planners", "uad", "--out", str(scratch),
               "--jobs", str(jobs)]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        # run from the scratch folder: a dodgelab in the current folder would shadow ``here``
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False,
                              cwd=ctx.scratch)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(f"sweep --jobs {jobs} failed: {done.stderr.strip()[-400:]}")
        lines = (scratch / "results.jsonl").read_text(encoding="utf-8").splitlines()
        out["local_tasks"] = len(lines)
        out[f"local_wall_s_{jobs}w"] = wall
        out[f"local_cpu_s_{jobs}w"] = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
        out[f"local_trials_per_s_{jobs}w"] = len(lines) / wall
    out["local_ratio_2w_1w"] = out["local_wall_s_1w"] / out["local_wall_s_2w"]
    out["local_load_avg_1min"] = os.getloadavg()[0]
    return out
