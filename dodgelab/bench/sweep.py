"""Benchmark ``sweep_throughput``: replays per second with 1 and 2 workers, Dask and local.

Dask: the smoke sample logs × a small ``threat.alpha`` grid run through
:func:`run_sweep` on a ``LocalCluster`` of 1, then 2 worker processes (one thread each,
the runner's worker environment and :func:`dodgelab.runner.dask_local_config`; with 2,
each prefers its own contiguous block of the trial-ordered tasks, so the 3 trials are
perceived 4 times, not 6). Cluster start-up and the first imports on every worker are
excluded (the cluster is started and warmed first); the clock runs from submitting the
grid to the last result on disk. Figures: ``trials_per_s_1w``, ``trials_per_s_2w`` and
their ratio, the workers' CPU (``worker_cpu_s_*``, the busier one
``worker_cpu_max_s_*``, and ``cpu_bound_ratio_2w_1w`` = one worker's CPU / the busier of
two: the ratio with a free core per worker), plus p50/p95 of the per-task time with one
worker (the gaps between completions).

Local: what a user waits for. The whole command ``dodgelab sweep LOGS --param
threat.alpha=... --planners uad --jobs N`` runs as a fresh process started the way the
``dodgelab`` console script starts (``dodgelab:console_script``), start-up, imports,
writing and exit included, with ``--jobs 1`` (everything in that one process: "one") and
``--jobs 2`` (that process plus one worker: forked from it after its imports, before any
task, on Linux, spawned elsewhere; see :mod:`dodgelab.runner`). ``local_tasks`` replays
each (24; 6 with ``--quick``); figures ``local_wall_s_1w``/``_2w``, the CPU seconds of
each command with its workers (``local_cpu_s_1w``/``_2w``) and ``local_ratio_2w_1w`` =
wall of ``--jobs 1`` / wall of ``--jobs 2`` (target ≥ 1.8 on 2 cores; other load on the
machine lowers it: ``load_avg_1min`` is printed beside it).

Both sweeps above are tiny (≈ 0.1 s tasks, 3 perception passes) and mostly measure
start-up and the 3 recordings: 3 trials cannot split evenly over 2 workers, and the serial
start of the command (imports, numba's kernel loading, the first task, interpreter exit ≈
1.4 s) is a third of the one-worker run. The sweeps the pool is for (the 1,008-trial grid
× 4 planners) perceive each of many recordings once and plan it with several planners.
The *representative* sweep (``rep_`` figures, not with ``--quick``) is that shape:
``REP_COPIES`` hard links of each smoke log under distinct names in the private scratch
folder (24 recordings, each perceived anew: the perception cache is keyed by path) ×
the 4 planners of the grid = 96 tasks in 24 groups of one perception pass + 4 replays,
run the same ways: the whole command with ``--jobs 1`` / ``--jobs 2`` (``rep_local_*``;
``REP_PAIRS`` interleaved pairs, the fastest of each side, every wall in
``rep_local_walls_s_*``) and Dask with 1 / 2 warmed workers (``rep_*``). Its one-worker
command takes ≈ 8 CPU-s, of which ≈ 0.7 s stays serial with two workers (interpreter,
imports, the kernels' first load in each process, exit), so it still tops out near
1.8×.

The *large* sweep (``large_local_*``, not with ``--quick``) is the same command on
``LARGE_COPIES`` links of each log: 96 recordings × 4 planners = 384 tasks, ≈ 30 CPU-s
with one worker, a tenth of the full grid's 4,032 replays. It is the size the local
2-worker target is read on: the serial start-up is then ≈ 2–3 % of the run, as it is
(less still) for the grid the pool is for, so the ratio measures the pool and not the
start-up; the representative and small figures stay beside it.
"""

from __future__ import annotations

import os
import shutil
import time
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark

#: Hard links per smoke log in the representative sweep (3 logs -> 24 recordings).
REP_COPIES = 8
#: Hard links per smoke log in the large sweep (3 logs -> 96 recordings × 4 planners =
#: 384 tasks, ≈ 30 CPU-s): the size the 2-worker target is read on (see the module doc)
LARGE_COPIES = 32
#: Interleaved ``--jobs 1`` / ``--jobs 2`` pairs of the representative local sweep (the
#: minimum wall of each side is its figure: other load only ever adds time)
REP_PAIRS = 2
#: How a local sweep's command is started: as the ``dodgelab`` console script is
#: (``dodgelab:console_script``), not ``python -m dodgelab.cli``
CONSOLE = ("import sys; sys.argv[0] = 'dodgelab'; from dodgelab import console_script; "
           "console_script()")
#: The planners of the grid (one perception pass, four replays per recording).
REP_PLANNERS = "uad,uad-notemporal,uad-nospatial,hover"


def _skip(why: str) -> dict[str, Any]:
    return {"skipped": why, "p50_ms": None, "p95_ms": None, "n": 0}


@benchmark("sweep_throughput")
def sweep_throughput(ctx: BenchContext) -> dict[str, Any]:
    """Trials/s of a sweep with 1 and 2 workers (Dask, then local) on the smoke logs."""
    from dodgelab.runner import dask_available, local_cluster, warm_worker
    from dodgelab.sweep import run_sweep

    logs = sorted((ctx.sample_logs / "smoke").glob("*.mcap"))
    if not logs:
        return _skip(f"no sample logs under {ctx.sample_logs / 'smoke'} (generate them as "
                     "sample_logs/README.md says)")
    # other load on the machine skews the ratios: report it beside the figures
    out: dict[str, Any] = {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    alphas = "0.25,0.5,0.75,1,1.5,2,3,4" if not ctx.quick else "0.5,1"
    out.update(_local_commands(ctx, logs, ["--param", f"threat.alpha={alphas}",
                                           "--planners", "uad"], "local"))
    rep = [] if ctx.quick else _rep_recordings(ctx, logs, REP_COPIES, "sweep-recordings")
    if rep:
        out.update(_local_commands(ctx, rep, ["--planners", REP_PLANNERS], "rep_local",
                                   pairs=REP_PAIRS))
        large = _rep_recordings(ctx, logs, LARGE_COPIES, "sweep-recordings-large")
        out.update(_local_commands(ctx, large, ["--planners", REP_PLANNERS], "large_local"))
        shutil.rmtree(ctx.scratch / "sweep-recordings-large", ignore_errors=True)
    if not dask_available():
        return {**out, **_skip("the Dask half needs dask[distributed]: pip install -e "
                               "'.[dask]' (the local figures are measured)")}
    from distributed import Client

    from dodgelab.runner import import_replay_stack

    # run_sweep's grouping loads the system (the planning stack) in this process: the
    # dodgelab command has done so before run_sweep, so it is done here before any clock
    # (it was counted in the first Dask sweep only, the small one with one worker)
    import_replay_stack(outputs=False)
    alphas = "0.5,1" if ctx.quick else "0.25,0.5,1,2"
    runs = [("", logs, [f"threat.alpha={alphas}"], ["uad"])]
    if rep:
        runs.append(("rep_", rep, [], REP_PLANNERS.split(",")))
    gaps_1w: list[float] = []
    for prefix, inputs, params, planners in runs:
        for workers in (1, 2):
            scratch = ctx.scratch / f"sweep-{prefix}{workers}w"
            shutil.rmtree(scratch, ignore_errors=True)
            with local_cluster(workers) as cluster, Client(cluster) as client:
                client.run(warm_worker)
                cpu0 = client.run(_process_cpu)
                stamps: list[float] = []
                t0 = time.perf_counter()
                res = run_sweep(inputs, params, planners, scratch,
                                executor="dask", scheduler=cluster.scheduler_address,
                                jobs=workers, progress=lambda d, t, s=stamps: s.append(
                                    time.perf_counter()))
                wall = time.perf_counter() - t0
                cpu1 = client.run(_process_cpu)
            per_worker = [cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0]
            out[f"{prefix}trials_per_s_{workers}w"] = res.ran / wall
            out[f"{prefix}wall_s_{workers}w"] = wall
            out[f"{prefix}worker_cpu_s_{workers}w"] = sum(per_worker)  # the workers' CPU
            out[f"{prefix}worker_cpu_max_s_{workers}w"] = max(per_worker, default=0.0)
            out[f"{prefix}tasks"] = res.total
            out["failed"] = out.get("failed", 0) + res.failed
            if workers == 1 and not prefix:
                gaps_1w = list(np.diff([t0, *stamps[1:]]))
        out[f"{prefix}ratio_2w_1w"] = (out[f"{prefix}trials_per_s_2w"]
                                       / out[f"{prefix}trials_per_s_1w"])
        # what the ratio would be with a free core per worker: one worker's CPU over the
        # busier of two (the scheduler's CPU not counted); other load does not move it much
        if out[f"{prefix}worker_cpu_max_s_2w"] > 0:
            out[f"{prefix}cpu_bound_ratio_2w_1w"] = (out[f"{prefix}worker_cpu_s_1w"]
                                                     / out[f"{prefix}worker_cpu_max_s_2w"])
    ms = np.asarray(gaps_1w) * 1e3
    out.update({"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
                "n": int(ms.size)})
    out["load_avg_1min_end"] = os.getloadavg()[0]
    return out


def _process_cpu() -> float:
    """CPU seconds of the calling process so far (run on each Dask worker)."""
    return time.process_time()


def _rep_recordings(ctx: BenchContext, logs: list, copies: int, name: str) -> list:
    """``copies`` hard links (copies where links fail) of each log, under distinct names
    in the scratch folder ``name``: one recording each for the perception cache."""
    folder = ctx.scratch / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    made = []
    for k in range(copies):
        for log in logs:
            dst = folder / f"{log.stem}-c{k}{log.suffix}"
            try:
                os.link(log, dst)
            except OSError:
                shutil.copyfile(log, dst)
            made.append(dst)
    return sorted(made)


def _local_commands(ctx: BenchContext, logs: list, grid: list[str], prefix: str,
                    pairs: int = 1) -> dict[str, Any]:
    """The whole ``dodgelab sweep LOGS GRID`` command with ``--jobs 1`` and ``--jobs 2``
    (see the module docstring), ``pairs`` times, interleaved: wall and CPU seconds,
    start-up included, of the fastest run of each side (every wall in ``_walls_``);
    figures named ``{prefix}_...``."""
    import resource
    import subprocess
    import sys
    from pathlib import Path

    import dodgelab

    env = dict(os.environ)
    here = str(Path(dodgelab.__file__).resolve().parents[1])  # the dodgelab measured here
    env["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [env.get("PYTHONPATH")])])
    out: dict[str, Any] = {}
    runs: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    for _ in range(max(1, pairs)):
        for jobs in (1, 2):
            scratch = ctx.scratch / f"sweep-{prefix}-{jobs}w"
            shutil.rmtree(scratch, ignore_errors=True)
            cmd = [sys.executable, "-c", CONSOLE, "sweep",
                   *(str(Path(p).resolve()) for p in logs), *grid, "--out", str(scratch),
                   "--jobs", str(jobs)]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            # run from the scratch folder: a dodgelab in the current folder would shadow
            # ``here``
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False,
                                  cwd=ctx.scratch)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if done.returncode != 0:
                raise RuntimeError(f"sweep --jobs {jobs} failed: {done.stderr.strip()[-400:]}")
            lines = (scratch / "results.jsonl").read_text(encoding="utf-8").splitlines()
            out[f"{prefix}_tasks"] = len(lines)
            runs[jobs].append((wall, (r1.ru_utime + r1.ru_stime) - (r0.ru_utime
                                                                     + r0.ru_stime)))
            shutil.rmtree(scratch, ignore_errors=True)
    for jobs, got in runs.items():
        wall, cpu = min(got)
        out[f"{prefix}_wall_s_{jobs}w"] = wall
        out[f"{prefix}_cpu_s_{jobs}w"] = cpu
        out[f"{prefix}_trials_per_s_{jobs}w"] = out[f"{prefix}_tasks"] / wall
        if len(got) > 1:
            out[f"{prefix}_walls_s_{jobs}w"] = [round(w, 3) for w, _ in got]
    out[f"{prefix}_ratio_2w_1w"] = out[f"{prefix}_wall_s_1w"] / out[f"{prefix}_wall_s_2w"]
    out[f"{prefix}_load_avg_1min"] = os.getloadavg()[0]
    return out
