"""Benchmark ``synth``: wall-clock per 3-second synthetic trial (planning to closed file)."""

from __future__ import annotations

from typing import Any

from dodgelab.bench import BenchContext, benchmark, time_calls


@benchmark("synth")
def bench_synth(ctx: BenchContext) -> dict[str, Any]:
    """Synthesise a 3 s hover trial (compressed transport) and a 3 s flight trial (raw).

    On one core, as the target says: OpenCV is held to one thread while timing (as in
    ``synth --jobs N`` workers); its threads would otherwise borrow a second core.
    """
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        res = _bench_synth(ctx)
    finally:
        cv2.setNumThreads(threads)
    res["opencv_threads"] = 1
    return res


def _bench_synth(ctx: BenchContext) -> dict[str, Any]:
    from dodgelab.synth.record import synth_trial
    from dodgelab.synth.scenario import Scenario

    ctx.scratch.mkdir(parents=True, exist_ok=True)
    out = ctx.scratch / "synth_bench.mcap"
    n = 1 if ctx.quick else 3
    i = {"k": 0}

    def one() -> None:
        i["k"] += 1
        synth_trial(Scenario(index=i["k"], kind="hover", duration_s=3.0, distance_m=4.0), out)

    res = time_calls(one, n, warmup=0)
    raw = time_calls(lambda: synth_trial(
        Scenario(index=99, kind="flight", duration_s=3.0, distance_m=4.0), out,
        transport="raw"), 1, warmup=0)
    res["raw_transport_p50_ms"] = raw["p50_ms"]
    res["trial_s"] = 3.0
    res["mb_per_trial_compressed"] = None
    synth_trial(Scenario(index=0, kind="hover", duration_s=3.0, distance_m=4.0), out)
    res["mb_per_trial_compressed"] = out.stat().st_size / 1e6
    return res
