"""replay.rrd's depth: the recording's compressedDepth PNG passed through as it is
(EncodedDepthImage, full resolution), any other depth as the subsampled DepthImage."""

from __future__ import annotations

import dataclasses
import struct
import zlib
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from bagfactory import write_mcap
from rerun.chunk import RrdReader
from test_export_outputs import make_frames, make_trace

from dodgelab.export import rerun as er
from dodgelab.export.view import view_frame
from dodgelab.log import decode, open_recording
from dodgelab.log.png import png16_size
from dodgelab.sim.replay import run_replay

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"
DEPTH_IMG = er.DEPTH + "/image"


@pytest.fixture(scope="module")
def smoke_trace():  # type: ignore[no-untyped-def]
    tr = run_replay(SMOKE, planner="uad", keypoints="recorded", keep_frames=True)
    tr.frames = list(tr.frames)
    return tr


def _entity(rrd: Path, path: str) -> tuple[dict[str, list], list[tuple[int, dict]]]:
    """(static columns, temporal rows (ros_time, {column: value}) in time order) of one
    entity of ``rrd``, as the SDK's reader gives them."""
    static: dict[str, list] = {}
    rows: list[tuple[int, dict]] = []
    for ch in RrdReader(rrd).stream():
        if ch.entity_path != path:
            continue
        rb = ch.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n]
        if ch.is_static:
            static.update({n: rb.column(n).to_pylist()[0] for n in names})
            continue
        t = rb.column("ros_time").cast("int64").to_pylist()
        cols = {n: rb.column(n).to_pylist() for n in names}
        rows += [(t[i], {n: cols[n][i] for n in names}) for i in range(len(t))]
    rows.sort(key=lambda r: r[0])
    return static, rows


def _logged_depth(log: Path) -> dict[int, object]:
    """The depth messages of ``log`` by header stamp (ns)."""
    rec = open_recording(log)
    out = {}
    for m in rec.messages():
        if m.topic == rec.roles["depth"]:
            out[m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec] = m.msg
    return out


def test_compressed_depth_png_is_logged_as_it_is(smoke_trace, tmp_path: Path  # type: ignore[no-untyped-def]
                                                 ) -> None:
    """Every DEPTH_EVERY-th frame of a compressedDepth log: one EncodedDepthImage row, its
    blob the message's bytes after the 12-byte header, decoding (libpng) to exactly the
    depth perception decodes from that message, at full resolution, under a depth pinhole
    with the colour's intrinsics at full resolution; no DepthImage anywhere."""
    rrd = er.write_rrd(smoke_trace, iter(smoke_trace.frames), tmp_path / "r.rrd",
                       recording_id="d")
    static, rows = _entity(rrd, DEPTH_IMG)
    stamps = [f.stamp_ns for i, f in enumerate(smoke_trace.frames) if i % er.DEPTH_EVERY == 0]
    assert [t for t, _ in rows] == stamps and len(stamps) == 25
    assert static["EncodedDepthImage:media_type"] == ["image/png"]
    assert static["EncodedDepthImage:meter"] == [1000.0]  # units per metre: mm
    assert "EncodedDepthImage:colormap" in static
    assert all(n.startswith("EncodedDepthImage:") for _, r in rows for n in r)
    assert all(n.startswith("EncodedDepthImage:") for n in static)
    msgs = _logged_depth(SMOKE)
    for t, r in rows:
        blob = bytes(r["EncodedDepthImage:blob"][0])
        raw = np.asarray(msgs[t].data, np.uint8).tobytes()
        assert blob == raw[12:]  # the 12-byte header stripped, nothing else
        mm = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_UNCHANGED)
        assert mm.dtype == np.uint16 and mm.shape == (480, 640)
        ref = decode.depth_image(msgs[t], "depth")  # perception's decoder, metres
        assert ref.shape == mm.shape and mm.max() > 1000
        assert np.array_equal(np.multiply(mm, np.float32(1e-3), dtype=np.float32), ref)
        assert np.array_equal(mm, np.round(ref.astype(np.float64) * 1000).astype(np.uint16))
    pin, _ = _entity(rrd, er.DEPTH)
    cam = smoke_trace.frames[0].camera
    assert pin["Pinhole:resolution"][0] == [cam.width, cam.height] == [640, 480]
    K = np.asarray(pin["Pinhole:image_from_camera"][0]).reshape(3, 3).T  # column-major
    assert np.allclose(K, cam.K, rtol=1e-6)
    image_pin, _ = _entity(rrd, er.IMAGE)
    assert image_pin["Pinhole:image_from_camera"] == pin["Pinhole:image_from_camera"]
    # two writes, the same bytes
    again = er.write_rrd(smoke_trace, iter(smoke_trace.frames), tmp_path / "r2.rrd",
                         recording_id="d")
    assert again.read_bytes() == rrd.read_bytes()


def test_a_mixed_stream_logs_every_depth_subsampled(smoke_trace, tmp_path: Path  # type: ignore[no-untyped-def]
                                                    ) -> None:
    """When one depth frame has no PNG, every depth frame takes the DepthImage path (one
    pinhole fits all): the file is byte for byte the one written from the decoded frames
    with no PNG at all."""
    full = list(open_recording(SMOKE).iter_frames(decode_rgb="raw"))
    assert all(f.depth_png is not None for f in full)
    no_png = [dataclasses.replace(f, depth_png=None) for f in full]
    mixed = list(full)
    mixed[3] = no_png[3]
    a = er.write_rrd(smoke_trace, iter(no_png), tmp_path / "a.rrd", recording_id="m")
    b = er.write_rrd(smoke_trace, iter(mixed), tmp_path / "b.rrd", recording_id="m")
    assert a.read_bytes() == b.read_bytes()
    static, rows = _entity(a, DEPTH_IMG)
    assert len(rows) == 25 and "DepthImage:buffer" in rows[0][1]
    fmt = rows[0][1]["DepthImage:format"][0]
    assert (fmt["width"], fmt["height"]) == (320, 240)
    pin, _ = _entity(a, er.DEPTH)
    assert pin["Pinhole:resolution"][0] == [320, 240]
    # the kept frames of a mixed stream are not modified
    assert mixed[0].depth_png is not None and full[0].depth_png is not None


@pytest.mark.parametrize("kw", [dict(depth_encoding="16UC1"), dict(depth_encoding="32FC1"),
                                dict(compressed="jpeg")])
def test_which_depth_takes_which_path(tmp_path: Path, kw: dict) -> None:
    """Raw 16UC1 and 32FC1 Images log DepthImage (subsampled); a compressedDepth 16UC1
    PNG logs EncodedDepthImage (full resolution), decoding to the frame's depth."""
    log = write_mcap(tmp_path / "x.mcap", n_frames=7, **kw)
    frames = list(open_recording(log).iter_frames())
    png = "compressed" in kw
    assert all((f.depth_png is not None) == png for f in frames)
    rrd = er.write_rrd(make_trace(7), iter(frames), tmp_path / "x.rrd", recording_id="x")
    static, rows = _entity(rrd, DEPTH_IMG)
    assert len(rows) == 3  # frames 0, 3, 6
    if png:
        for (_, r), f in zip(rows, frames[::er.DEPTH_EVERY], strict=True):
            mm = cv2.imdecode(np.frombuffer(bytes(r["EncodedDepthImage:blob"][0]), np.uint8),
                              cv2.IMREAD_UNCHANGED)
            assert np.array_equal(np.multiply(mm, np.float32(1e-3), dtype=np.float32),
                                  f.depth_m)
    else:
        assert "DepthImage:buffer" in rows[0][1] and "EncodedDepthImage:blob" not in rows[0][1]
        fmt = rows[0][1]["DepthImage:format"][0]
        assert (fmt["width"], fmt["height"]) == (32, 24)  # 64x48 subsampled by 2


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def _msg(payload: bytes, fmt: str = "16UC1; compressedDepth png") -> SimpleNamespace:
    return SimpleNamespace(format=fmt, data=np.frombuffer(bytes(12) + payload, np.uint8))


def test_only_a_16_bit_grey_png_of_millimetres_passes() -> None:
    """decode.depth_png hands over the PNG of a 16UC1 compressedDepth message (a view, no
    copy) and nothing else: 8-bit or colour PNGs, a damaged header, a truncated or
    foreign payload, 32FC1 (inverse depth), RVL and a raw Image give None. The header
    check agrees with libpng on what each PNG is."""
    rng = np.random.default_rng(2)
    d16 = rng.integers(0, 9000, (6, 5), dtype=np.uint16)
    good = _png(d16)
    assert png16_size(good) == (5, 6)
    m = _msg(good)
    view = decode.depth_png(m)
    assert isinstance(view, memoryview) and bytes(view) == good
    assert np.shares_memory(np.frombuffer(view, np.uint8), m.data)  # a view of the message
    assert decode.depth_png(_msg(good, "mono16; compressedDepth")) is not None
    bad_crc = bytearray(good)
    bad_crc[20] ^= 0x01  # a bit of the IHDR width flipped: the chunk's CRC no longer holds
    bad = {
        "8-bit": _png(d16.astype(np.uint8)),
        "16-bit colour": _png(np.dstack([d16] * 3)),
        "ihdr crc": bytes(bad_crc),
        "truncated": good[:30],
        "jpeg": cv2.imencode(".jpg", d16.astype(np.uint8))[1].tobytes(),
        "empty": b"",
    }
    for name, payload in bad.items():
        assert decode.depth_png(_msg(payload)) is None, name
        assert png16_size(payload) is None, name
        img = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_UNCHANGED) \
            if payload else None
        assert img is None or img.dtype != np.uint16 or img.ndim != 2 or name == "ihdr crc"
    assert decode.depth_png(_msg(good, "32FC1; compressedDepth png")) is None
    assert decode.depth_png(_msg(good, "16UC1; compressedDepth rvl")) is None
    assert decode.depth_png(SimpleNamespace(encoding="16UC1", data=np.zeros(4, np.uint8))) \
        is None


def _ihdr_png(width: int, height: int, depth: int, colour: int) -> bytes:
    """A PNG signature and an IHDR chunk (its CRC by zlib, not by dodgelab)."""
    body = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    crc = zlib.crc32(b"IHDR" + body) & 0xFFFFFFFF
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + body + struct.pack(">I", crc)


def test_png16_size_reads_the_header_fields() -> None:
    assert png16_size(_ihdr_png(640, 480, 16, 0)) == (640, 480)
    assert png16_size(_ihdr_png(848, 480, 16, 0) + b"rest") == (848, 480)
    for depth, colour in ((8, 0), (16, 2), (16, 4), (8, 3)):
        assert png16_size(_ihdr_png(640, 480, depth, colour)) is None
    assert png16_size(_ihdr_png(0, 480, 16, 0)) is None


def test_a_frame_whose_png_does_not_fit_falls_back(tmp_path: Path) -> None:
    """A frame carrying an 8-bit PNG, garbage, or a 16-bit PNG of another size than its
    depth keeps the subsampled depth (no crash), and the recording is the one written
    without any PNG."""
    frames = make_frames(4)
    small = _png(np.zeros((240, 320), np.uint16))
    odd = [memoryview(_png(np.zeros((480, 640), np.uint8))), memoryview(b"\x89PNG garbage"),
           memoryview(small), None]
    with_png = [dataclasses.replace(f, depth_png=p) for f, p in zip(frames, odd, strict=True)]
    for i, f in enumerate(with_png):
        vf = view_frame(f, 0)
        assert vf.depth_png is None and vf.depth_sub is not None, i
        assert np.array_equal(vf.depth_sub, frames[i].depth_m[::2, ::2])
    a = er.write_rrd(make_trace(4), iter(with_png), tmp_path / "a.rrd", recording_id="f")
    b = er.write_rrd(make_trace(4), iter(frames), tmp_path / "b.rrd", recording_id="f")
    assert a.read_bytes() == b.read_bytes()
    # and a PNG that fits passes, on the DEPTH_EVERY grid only
    mm = np.repeat(np.arange(480, dtype=np.uint16)[:, None] * 10 + 500, 640, axis=1)
    fit = dataclasses.replace(frames[0], depth_m=np.multiply(mm, np.float32(1e-3),
                                                             dtype=np.float32),
                              depth_png=memoryview(_png(mm)))
    assert view_frame(fit, 0).depth_png == _png(mm) and view_frame(fit, 0).depth_sub is None
    assert view_frame(fit, 1).depth_png is None and view_frame(fit, 1).depth_sub is None


def test_a_png_larger_than_the_subsampled_image_is_not_passed(smoke_trace, tmp_path: Path  # type: ignore[no-untyped-def]
                                                              ) -> None:
    """A 16-bit PNG of the right size but more bytes than the 2x-subsampled uint16 image
    (2 * 320 * 240 = 153,600 here; a noisy sensor's) keeps the subsampled depth; one
    such frame in a stream of passing PNGs puts every depth frame on the subsampled path,
    as if none had a PNG (its PNGs decoded to the same pixels)."""
    rng = np.random.default_rng(4)
    full = list(open_recording(SMOKE).iter_frames(decode_rgb="raw"))
    d = full[0].depth_m
    noisy = rng.integers(1, 60000, d.shape, dtype=np.uint16)
    big = _png(noisy)
    assert len(big) > 2 * 320 * 240 and png16_size(big) == (640, 480)
    exact = _png(np.full(d.shape, 1234, np.uint16))
    assert len(exact) <= 2 * 320 * 240
    from dodgelab.export.view import png_passes
    assert not png_passes(big, 640, 480) and png_passes(exact, 640, 480)
    assert not png_passes(exact, 320, 240) and not png_passes(exact, 640, 481)
    noisy_frame = dataclasses.replace(full[0], depth_m=np.multiply(
        noisy, np.float32(1e-3), dtype=np.float32), depth_png=memoryview(big))
    vf = view_frame(noisy_frame, 0)
    assert vf.depth_png is None and np.array_equal(vf.depth_sub, noisy_frame.depth_m[::2, ::2])
    mixed = [noisy_frame, *full[1:]]
    no_png = [dataclasses.replace(f, depth_png=None) for f in mixed]
    a = er.write_rrd(smoke_trace, iter(mixed), tmp_path / "a.rrd", recording_id="b")
    b = er.write_rrd(smoke_trace, iter(no_png), tmp_path / "b.rrd", recording_id="b")
    assert a.read_bytes() == b.read_bytes()
