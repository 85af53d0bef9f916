"""Benchmark ``replay_scaling``: does the replay stay linear in the length of the log?

The same scene (a hovering UAV, one throw at 1.2 s, the thrower idle afterwards) is
synthesised at 2.5, 10 and 40 s (2.5 and 10 s with ``--quick``) and replayed in-process
with ``uad`` (recorded keypoints, no output files). ``realtime_factor`` = trial length /
replay wall time per length; ``ratio_longest_vs_shortest`` is the target figure
(flat within 20 %: ≥ 0.8).
"""

from __future__ import annotations

import time
from typing import Any

from dodgelab.bench import BenchContext, benchmark


@benchmark("replay_scaling")
def bench_replay_scaling(ctx: BenchContext) -> dict[str, Any]:
    """Replay real-time factor of one scene at three lengths."""
    from dodgelab.metrics.result import build_result
    from dodgelab.sim.replay import run_replay
    from dodgelab.synth.record import synth_trial
    from dodgelab.synth.scenario import Scenario

    ctx.scratch.mkdir(parents=True, exist_ok=True)
    lengths = (2.5, 10.0) if ctx.quick else (2.5, 10.0, 40.0)
    out: dict[str, Any] = {}
    rtf = []
    wall_ms = []
    for dur in lengths:
        log = ctx.scratch / f"scaling_{dur:g}s.mcap"
        synth_trial(Scenario(index=7, kind="hover", duration_s=dur, distance_m=4.0,
                             release_s=1.2), log)
        run_replay(log, "uad")  # warm: kernels loaded, caches filled
        t0 = time.perf_counter()
        res = build_result(run_replay(log, "uad"))
        wall = time.perf_counter() - t0
        wall_ms.append(wall * 1e3)
        rtf.append(dur / wall)
        out[f"realtime_factor_{dur:g}s"] = round(dur / wall, 3)
        out[f"evaluations_{dur:g}s"] = res["planner_stats"]["evaluations"]
    out["ratio_longest_vs_shortest"] = round(rtf[-1] / rtf[0], 3)
    out["p50_ms"] = wall_ms[-1]
    out["p95_ms"] = wall_ms[-1]
    out["n"] = 1
    return out
