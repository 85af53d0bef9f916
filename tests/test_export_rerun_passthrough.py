"""replay.rrd takes the log's JPEG/PNG colour bytes as they are (no decode, no re-encode)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
from rerun.chunk import RrdReader
from test_export_outputs import make_frames, make_trace

from dodgelab.export import rerun as er
from dodgelab.log import open_recording
from dodgelab.sim.replay import run_replay

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"
RGB = "/world/camera/image/rgb"


def _rgb_rows(rrd: Path) -> tuple[list[bytes], list, list]:
    """(blobs in time order, per-row media types, static media types) of the colour image."""
    rows, static = [], []
    for ch in RrdReader(rrd).stream():
        if ch.entity_path != RGB:
            continue
        rb = ch.to_record_batch()
        if ch.is_static:
            static += rb.column("EncodedImage:media_type").to_pylist()
            continue
        t = rb.column("ros_time").cast("int64").to_pylist()
        blob = rb.column("EncodedImage:blob").to_pylist()
        media = (rb.column("EncodedImage:media_type").to_pylist()
                 if "EncodedImage:media_type" in rb.schema.names else [None] * len(t))
        rows += zip(t, blob, media, strict=True)
    rows.sort(key=lambda r: r[0])
    return [bytes(b[0]) for _, b, _ in rows], [m for _, _, m in rows], static


def test_encoded_frames_pass_through_byte_for_byte(tmp_path: Path) -> None:
    frames = make_frames(4)
    enc = []
    for k, f in enumerate(frames):
        ext, media = (".png", "image/png") if k == 2 else (".jpg", "image/jpeg")
        ok, buf = cv2.imencode(ext, cv2.cvtColor(f.rgb, cv2.COLOR_RGB2BGR))
        assert ok
        enc.append((media, buf.tobytes()))
    # frames with bytes only (as a replay with recorded keypoints keeps them)
    mixed = [dataclasses.replace(f, rgb=None, rgb_encoded=e)
             for f, e in zip(frames, enc, strict=True)]
    rrd = er.write_rrd(make_trace(4), iter(mixed), tmp_path / "mixed.rrd", recording_id="m")
    blobs, media, _ = _rgb_rows(rrd)
    assert blobs == [b for _, b in enc]
    assert [m[0] for m in media] == [m for m, _ in enc]  # a media type per row when mixed
    jpeg_only = [dataclasses.replace(f, rgb_encoded=("image/jpeg", enc[0][1]))
                 for f in frames[:2]]
    rrd = er.write_rrd(make_trace(2), iter(jpeg_only), tmp_path / "jpeg.rrd",
                       recording_id="j")
    blobs, _, static = _rgb_rows(rrd)
    assert blobs == [enc[0][1]] * 2 and static == [["image/jpeg"]]


def test_replay_keeps_the_logs_jpeg_and_does_not_decode_it() -> None:
    rec = open_recording(SMOKE)
    logged, depth = {}, {}
    for m in rec.messages():
        if m.topic in (rec.roles["rgb"], rec.roles["depth"]):
            stamp = m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
            (logged if m.topic == rec.roles["rgb"] else depth)[stamp] = bytes(m.msg.data)
    trace = run_replay(SMOKE, planner="hover", keep_frames=True)
    assert len(trace.frames) == len(logged) > 0
    for i, f in enumerate(trace.frames):
        # kept as what the view shows: no pixels (recorded keypoints: nobody needs them),
        # the log's bytes, and on every DEPTH_EVERY-th frame only the recording's depth
        # PNG (compressedDepth: its bytes after the 12-byte header), no subsampled depth
        assert not hasattr(f, "rgb") and not hasattr(f, "depth_m")
        assert f.rgb_encoded == ("image/jpeg", logged[f.stamp_ns])
        assert f.depth_sub is None
        assert (f.depth_png is not None) == (i % er.DEPTH_EVERY == 0)
        if f.depth_png is not None:
            assert type(f.depth_png) is bytes and f.depth_png == depth[f.stamp_ns][12:]
    img = cv2.imdecode(np.frombuffer(trace.frames[0].rgb_encoded[1], np.uint8),
                       cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
