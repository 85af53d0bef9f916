"""Benchmark ``read_peer``: dodgelab's reader against mcap + mcap_ros2 on the same file.

Both read the raw-transport copy of a smoke trial (rgb8 / 16UC1 ``Image``, as a rig
records) and decode every message: the peer with ``mcap.reader.make_reader`` and
``mcap_ros2``'s decoder, each image turned into the same numpy arrays dodgelab hands on
(uint8 H×W×3 colour, float32 metres depth). dodgelab also pairs frames with poses and
keypoints, which the peer does not. ``ratio`` = peer seconds / dodgelab seconds (≥ 1:
dodgelab at least as fast).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark
from dodgelab.bench.read import _read_fps, raw_trial


def _peer(path: Path) -> tuple[float, int]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    n = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, _ch, _msg, ros in reader.iter_decoded_messages():
            if schema is not None and schema.name == "sensor_msgs/msg/Image":
                buf = np.frombuffer(bytes(ros.data), dtype=np.uint8)
                if ros.encoding == "16UC1":
                    img = buf.view("<u2").reshape(ros.height, ros.width).astype(np.float32)
                    img *= np.float32(1e-3)
                else:
                    img = buf.reshape(ros.height, ros.width, -1)
                n += img.size > 0
    return time.perf_counter() - t0, n


@benchmark("read_peer")
def bench_read_peer(ctx: BenchContext) -> dict[str, Any]:
    """Decode every message of a raw-transport smoke trial: dodgelab vs mcap + mcap_ros2."""
    src, raw, reps = raw_trial(ctx)
    ours = _read_fps(raw, reps)
    peer = [_peer(raw) for _ in range(reps)]
    best = min(s for s, _ in peer)
    return {"p50_ms": ours["seconds"] * 1e3, "p95_ms": ours["seconds"] * 1e3, "n": reps,
            "dodgelab_s": round(ours["seconds"], 4), "peer_s": round(best, 4),
            "peer_images": peer[0][1], "frames": ours["frames"],
            "ratio": round(best / ours["seconds"], 3), "file": src.name}
