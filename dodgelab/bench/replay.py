"""Benchmarks ``replay_trial`` and ``replay_trial_rerun``: one closed-loop smoke replay."""

from __future__ import annotations

import shutil
from typing import Any

import numpy as np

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


def _rrd_write(ctx: BenchContext) -> dict[str, float]:
    """CPU of the process (the SDK's encoder threads included), CPU of the calling thread
    alone (building the content and chunks; the rest is the SDK's encoding, LZ4 and
    footer) and wall time of writing replay.rrd alone from a replayed trace, median and
    minimum over the repeats. Each write goes to a new file, as a replay writes into its
    new folder (renamed over an existing file it costs ≈ 1.5–2 ms more in the calling
    thread: ext4's writeback at such a rename). ``rrd_sdk_floor_*``: the process CPU of the
    SDK alone writing the same recording's finished chunks and blueprint (no content to
    build, no footer rewrite) — what no change on this side of the SDK goes below."""
    import time

    from dodgelab.export import rerun as er
    from dodgelab.export.rerun import write_rrd
    from dodgelab.sim.replay import run_replay

    trace = run_replay(sample_trial(ctx), planner="uad", keypoints="recorded",
                       keep_frames=True)
    frames = list(trace.frames)
    out = ctx.scratch / "rrd_only.rrd"
    write_rrd(trace, iter(frames), out, recording_id="bench")  # warm-up
    cpu, own, wall = [], [], []
    for _ in range(3 if ctx.quick else 7):
        out.unlink(missing_ok=True)
        c0, h0, t0 = time.process_time(), time.thread_time(), time.perf_counter()
        write_rrd(trace, iter(frames), out, recording_id="bench")
        cpu.append((time.process_time() - c0) * 1e3)
        own.append((time.thread_time() - h0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    log = er.ChunkLog(int(trace.t0_ns))
    er.log_trace(log, trace, iter(frames))
    chunks, bp = log.chunks(), er.blueprint_chunks(eye=er.side_eye(trace))
    er.write_chunks(chunks, out, bp)  # warm-up
    floor = []
    for _ in range(3 if ctx.quick else 7):
        out.unlink(missing_ok=True)
        c0 = time.process_time()
        er.write_chunks(chunks, out, bp)
        floor.append((time.process_time() - c0) * 1e3)
    return {"rrd_cpu_p50_ms": round(float(np.median(cpu)), 1),
            "rrd_cpu_min_ms": round(min(cpu), 1),
            "rrd_thread_cpu_p50_ms": round(float(np.median(own)), 1),
            "rrd_wall_p50_ms": round(float(np.median(wall)), 1),
            "rrd_sdk_floor_cpu_p50_ms": round(float(np.median(floor)), 1),
            "rrd_sdk_floor_cpu_min_ms": round(min(floor), 1)}


@benchmark("replay_trial_rerun")
def bench_replay_trial_rerun(ctx: BenchContext) -> dict[str, Any]:
    """The same replay writing replay.rrd too; ``ratio_vs_no_rerun`` is the cost of the .rrd
    (wall p50s), ``cpu_ratio_vs_no_rerun`` the same in CPU of the calling thread, and
    ``rrd_share`` the process CPU of writing the .rrd alone over the plain replay's CPU
    (the issue's target: ≤ 0.10), ``rrd_sdk_floor_share`` the same for the SDK's part
    alone (:func:`_rrd_write`)."""
    res = _bench(ctx, rerun=True)
    base = _bench(ctx, rerun=False)
    res["ratio_vs_no_rerun"] = round(res["p50_ms"] / base["p50_ms"], 3)
    res["cpu_ratio_vs_no_rerun"] = round(res["cpu_p50_ms"] / base["cpu_p50_ms"], 3)
    res.update(_rrd_write(ctx))
    res["rrd_share"] = round(res["rrd_cpu_p50_ms"] / base["cpu_p50_ms"], 3)
    res["rrd_sdk_floor_share"] = round(res["rrd_sdk_floor_cpu_p50_ms"] / base["cpu_p50_ms"], 3)
    return res
