"""Benchmarks ``replay_trial`` and ``replay_trial_rerun``: one closed-loop smoke replay."""

from __future__ import annotations

import shutil
from typing import Any

from dodgelab.bench import BenchContext, benchmark, time_calls
from dodgelab.bench.read import sample_trial


def _bench(ctx: BenchContext, rerun: bool) -> dict[str, Any]:
    from dodgelab.log import open_recording
    from dodgelab.sim.batch import replay_to_dir

    log = sample_trial(ctx)
    out = ctx.scratch / ("replay_rrd" if rerun else "replay")
    dur = open_recording(log).read(images=False).tracks["uav"]
    duration_s = float(dur.t_ns[-1] - dur.t_ns[0]) * 1e-9

    def run() -> None:
        shutil.rmtree(out, ignore_errors=True)
        replay_to_dir(log, out, planner="uad", keypoints="recorded", rerun=rerun)

    res = time_calls(run, n=2 if ctx.quick else 5, warmup=1)
    res["trial_s"] = round(duration_s, 3)
    res["realtime_factor"] = round(duration_s / (res["p50_ms"] * 1e-3), 2)
    res["file"] = log.name
    return res


@benchmark("replay_trial")
def bench_replay_trial(ctx: BenchContext) -> dict[str, Any]:
    """Closed-loop replay of a smoke trial (recorded keypoints, uad), without Rerun."""
    return _bench(ctx, rerun=False)


@benchmark("replay_trial_rerun")
def bench_replay_trial_rerun(ctx: BenchContext) -> dict[str, Any]:
    """The same replay writing replay.rrd too; ``ratio_vs_no_rerun`` is the cost of the .rrd."""
    res = _bench(ctx, rerun=True)
    base = _bench(ctx, rerun=False)
    res["ratio_vs_no_rerun"] = round(res["p50_ms"] / base["p50_ms"], 3)
    return res
