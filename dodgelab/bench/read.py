"""Benchmark ``read``: per-frame decode of RGB-D + poses, beside rosbags' raw iteration."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark
from dodgelab.errors import InputNotFoundError


def sample_trial(ctx: BenchContext) -> Path:
    """The first committed smoke trial."""
    files = sorted((ctx.sample_logs / "smoke").glob("*.mcap"))
    if not files:
        raise InputNotFoundError(
            f"no sample logs under {ctx.sample_logs / 'smoke'}; regenerate them as "
            "sample_logs/README.md says")
    return files[0]


def raw_trial(ctx: BenchContext) -> tuple[Path, Path, int]:
    """(committed smoke trial, its raw-transport copy in the scratch folder, repetitions)."""
    src = sample_trial(ctx)
    raw = raw_copy(src, ctx.scratch / "read" / (src.stem + "_raw.mcap"))
    return src, raw, 2 if ctx.quick else 5


def raw_copy(src: Path, dst: Path) -> Path:
    """Re-encode ``src``'s colour/depth as raw rgb8/16UC1 Image topics (the rig default)."""
    from dodgelab.log import open_recording
    from dodgelab.log.msgs import IMAGE, MsgFactory
    from dodgelab.log.writer import McapBagWriter

    if dst.exists() and dst.stat().st_mtime >= src.stat().st_mtime:
        return dst
    dst.parent.mkdir(parents=True, exist_ok=True)
    rec = open_recording(src)
    f = MsgFactory()
    img_topics = {rec.roles.get("rgb"), rec.roles.get("depth")}
    with McapBagWriter(dst) as w:
        for m in rec.messages():
            if m.topic == rec.roles.get("rgb"):
                from dodgelab.log import decode

                t = decode.stamp_ns(m.msg.header)
                w.write("/camera/camera/color/image_raw", IMAGE,
                        f.image(t, m.msg.header.frame_id, decode.color_image(m.msg), "rgb8"),
                        m.log_ns)
            elif m.topic == rec.roles.get("depth"):
                from dodgelab.log import decode

                t = decode.stamp_ns(m.msg.header)
                d = np.round(decode.depth_image(m.msg) * 1000).astype(np.uint16)
                w.write("/camera/camera/aligned_depth_to_color/image_raw", IMAGE,
                        f.image(t, m.msg.header.frame_id, d, "16UC1"), m.log_ns)
            elif m.topic not in img_topics:
                w.write(m.topic, m.msgtype, m.msg, m.log_ns)
    return dst


def _read_fps(path: Path, reps: int) -> dict[str, Any]:
    from dodgelab.log import open_recording

    times, n = [], 0
    for _ in range(reps):
        t0 = time.perf_counter()
        rec = open_recording(path)
        n = 0
        for fr in rec.iter_frames():
            assert fr.rgb is not None and fr.depth_m is not None
            n += 1
        times.append(time.perf_counter() - t0)
    best = min(times)
    per_frame = np.array(times) / max(n, 1) * 1e3
    return {"frames": n, "fps": n / best, "p50_ms": float(np.percentile(per_frame, 50)),
            "p95_ms": float(np.percentile(per_frame, 95)), "seconds": best}


def _rosbags_raw(path: Path, reps: int) -> tuple[float, int]:
    from rosbags.rosbag2 import Reader

    best, nbytes = 1e9, 0
    for _ in range(reps):
        t0 = time.perf_counter()
        with Reader(path) as r:
            nbytes = sum(len(raw) for _c, _t, raw in r.messages())
        best = min(best, time.perf_counter() - t0)
    return best, nbytes


@benchmark("read")
def bench_read(ctx: BenchContext) -> dict[str, Any]:
    """Decode every RGB-D frame (+ poses, keypoints) of a smoke trial; raw and as committed."""
    src, raw, reps = raw_trial(ctx)
    ours = _read_fps(raw, reps)
    committed = _read_fps(src, max(1, reps // 2))
    rb_s, nbytes = _rosbags_raw(raw, reps)
    mb = nbytes / 1e6
    return {
        "p50_ms": ours["p50_ms"], "p95_ms": ours["p95_ms"], "n": ours["frames"] * reps,
        "fps_raw": round(ours["fps"], 1), "mb_per_s_raw": round(mb / ours["seconds"], 1),
        "rosbags_raw_iter_mb_per_s": round(mb / rb_s, 1),
        "ratio_vs_rosbags_raw": round(rb_s / ours["seconds"], 3),
        "fps_committed_transport": round(committed["fps"], 1),
        "realtime_factor_raw": round(ours["fps"] / 30.0, 1),
        "file": src.name,
    }
