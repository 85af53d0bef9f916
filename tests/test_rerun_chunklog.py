"""replay.rrd's chunks are built directly (ChunkLog); the SDK's own logging path
(RecordingStream → scratch file → chunks read back → renumbered) is the reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from test_export_outputs import make_frames, make_trace

from dodgelab.export import rerun as er
from dodgelab.sim.replay import run_replay

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"


@pytest.fixture(scope="module")
def smoke_trace():  # type: ignore[no-untyped-def]
    tr = run_replay(SMOKE, planner="uad", keypoints="recorded", keep_frames=True)
    tr.frames = list(tr.frames)
    return tr


def _table(chunks: list) -> list[tuple[str, str, pa.RecordBatch]]:
    return [(c.id, c.entity_path, c.to_record_batch()) for c in chunks]


def _assert_same_chunks(direct: list, reference: list) -> None:
    a, b = _table(direct), _table(reference)
    assert [(i, p) for i, p, _ in a] == [(i, p) for i, p, _ in b]
    for (_, p, ra), (_, _, rb) in zip(a, b, strict=True):
        assert ra.schema.names == rb.schema.names, p
        assert ra.schema.metadata == rb.schema.metadata, p
        for fa, fb in zip(ra.schema, rb.schema, strict=True):  # types, nullability, rerun: tags
            assert fa.equals(fb, check_metadata=True), (p, fa, fb)
        for name in ra.schema.names:  # row ids, timelines and every component, row by row
            assert ra.column(name).equals(rb.column(name)), (p, name)


def test_direct_chunks_are_the_sdk_logged_ones_on_a_smoke_trial(smoke_trace, tmp_path: Path
                                                                ) -> None:  # type: ignore[no-untyped-def]
    log = er.ChunkLog(int(smoke_trace.t0_ns))
    er.log_trace(log, smoke_trace, iter(smoke_trace.frames))
    direct = log.chunks()
    reference = er.raw_chunks(smoke_trace, iter(smoke_trace.frames), tmp_path / "scratch.part")
    assert len(direct) > 40 and not list(tmp_path.iterdir())
    _assert_same_chunks(direct, reference)
    # and the written files: byte for byte, whichever path built the chunks
    bp = er.default_blueprint(eye=er.side_eye(smoke_trace))
    t0 = int(smoke_trace.t0_ns)
    a = er.write_chunks(direct, tmp_path / "direct.rrd", bp, t0, "smoke-0000-uad")
    b = er.write_chunks(reference, tmp_path / "ref.rrd", bp, t0, "smoke-0000-uad")
    c = er.write_rrd(smoke_trace, iter(smoke_trace.frames), tmp_path / "replay.rrd",
                     recording_id="smoke-0000-uad")
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()


def test_direct_chunks_of_a_hand_built_trace_and_arms(tmp_path: Path) -> None:
    """Camera frames, clears and events (rows logged one by one), and an arm's entity
    prefix and colours, as the SDK logs them."""
    tr = make_trace(8)
    frames = make_frames(8)
    log = er.ChunkLog(int(tr.t0_ns))
    er.log_trace(log, tr, iter(frames))
    _assert_same_chunks(log.chunks(), er.raw_chunks(tr, iter(frames), tmp_path / "s.part"))
    arm = er.ChunkLog(int(tr.t0_ns), prefix="/hover")
    er.log_trace(arm, tr, None, sim_color=(1, 2, 3), arm="hover", properties=False)
    ref = [c for c in er.raw_chunks(tr, None, tmp_path / "s.part", sim_color=(1, 2, 3),
                                    arm="hover") if c.entity_path != "/__properties"]
    got = arm.chunks()
    assert {c.entity_path for c in got} == {"/hover" + c.entity_path for c in ref}
    for g, r in zip(got, ref, strict=True):
        assert g.entity_path == "/hover" + r.entity_path
        gb, rb = g.to_record_batch(), r.to_record_batch()
        for name in rb.schema.names[1:]:
            assert gb.column(name).equals(rb.column(name)), (r.entity_path, name)


def test_row_and_chunk_ids_count_in_logging_order() -> None:
    """Row n gets the TUID (base, 2^40 + n); chunks are numbered by their first row; log
    rows of one entity share a chunk even when other rows come between them."""
    base = 1_700_000_000_123_456_789
    log = er.ChunkLog(base)
    log.set_time("t", sequence=5)
    log.log("/a", rr.TextLog("one"))                                   # row 0
    log.send_columns("/b", indexes=[rr.TimeColumn("t", sequence=[1, 2, 3])],
                     columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))  # rows 1-3
    log.set_time("t", sequence=7)
    log.log("/a", rr.TextLog("two"))                                   # row 4
    log.log("/a", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)         # row 5
    chunks = log.chunks()
    assert [c.entity_path for c in chunks] == ["/a", "/b", "/a"]
    assert [c.is_static for c in chunks] == [False, False, True]

    def tuid(n: int) -> bytes:
        return (base << 64 | n).to_bytes(16, "big")

    rows = [c.to_record_batch().column(0).cast(pa.binary()).to_pylist() for c in chunks]
    assert rows == [[tuid(2**40), tuid(2**40 + 4)],
                    [tuid(2**40 + k) for k in (1, 2, 3)], [tuid(2**40 + 5)]]
    assert [c.id for c in chunks] == ["chunk_" + tuid(k).hex().upper() for k in range(3)]
    a = chunks[0].to_record_batch()
    assert a.column("t").to_pylist() == [5, 7]
    assert a.column("TextLog:text").to_pylist() == [["one"], ["two"]]
    assert np.allclose(chunks[1].to_record_batch().column("Scalars:scalars").to_pylist(),
                       [[1.0], [2.0], [3.0]])


def test_rrd_file_reads_back_with_deterministic_ids(tmp_path: Path) -> None:
    tr = make_trace(5)
    p = er.write_rrd(tr, iter(make_frames(5)), tmp_path / "r.rrd", recording_id="rid")
    ids = [c.id for c in RrdReader(p).stream()]
    assert ids == sorted(ids) and ids[0] == "chunk_" + er._tuid(int(tr.t0_ns), 0).hex().upper()


def test_batched_samples_and_margins_equal_the_per_candidate_ones(smoke_trace) -> None:  # type: ignore[no-untyped-def]
    """The candidates' samples and margins computed all at once are, bit for bit, those
    of sample_candidate and of the per-time margins (which the hand-ballistics tests
    check)."""
    from dodgelab.export.outputs_mcap import SPHERE_STEP_S, sample_candidate

    tab = er._Candidates(smoke_trace)
    n = len(tab.t_l)
    assert n > 20
    cands = [c for p in smoke_trace.perception for c in p.new_candidates
             if er.is_finite_candidate(c)]
    for step in (SPHERE_STEP_S, er.RRD_TRAJ_STEP_S):
        pos, off, rad = tab.samples(step)
        for i, c in enumerate(cands):
            ref = sample_candidate(smoke_trace, c, step)
            assert np.array_equal(pos[off[i]:off[i + 1]], ref.positions)
            assert np.array_equal(rad[off[i]:off[i + 1]], ref.radii)
    times = np.array([p.t_visible_s for p in smoke_trace.perception])
    rng = np.random.default_rng(0)
    mask = rng.random((len(times), n)) < 0.5
    table = tab.margin_table(times, mask)
    for r, t in enumerate(times):
        idx = np.flatnonzero(mask[r])
        assert np.array_equal(table[r, idx], tab.margins(idx, float(t)), equal_nan=True)
        assert np.isnan(table[r, ~mask[r]]).all()
    risk = tab.risk_margins(times)
    ref = np.array([tab.risk_margin(float(t)) for t in times])
    assert np.array_equal(risk, ref, equal_nan=True) and np.isfinite(risk).sum() > 10


def test_depth_mm_and_blobs_equal_the_per_frame_conversion() -> None:
    """One float32 buffer for every depth image gives the per-frame formula's bytes
    (×1000 + 0.5 in float32, non-finite → 0, clipped, truncated), NaN, ±inf, negative
    and out-of-range depths included; byte strings become one Blob array."""
    rng = np.random.default_rng(1)
    frames = [rng.uniform(-1.0, 80.0, (48, 64)).astype(np.float32) for _ in range(3)]
    frames[0][0, :4] = [np.nan, np.inf, -np.inf, 65.5349]
    frames[2] = frames[2][:30, :50]  # images of different sizes
    views = [f[::2, ::2] for f in frames]
    got = er._depth_mm(views).to_pylist()
    for v, g in zip(views, got, strict=True):
        ref = np.clip(np.nan_to_num(v * 1000.0 + 0.5, nan=0.0, posinf=0.0), 0, 65535)
        assert bytes(g) == ref.astype(np.uint16).tobytes()
    parts = [b"", b"\xff\xd8abc", bytes(range(256))]
    assert [bytes(b) for b in er._blobs(parts).to_pylist()] == parts


def test_kept_view_frames_write_the_file_the_decoded_frames_write(smoke_trace, tmp_path: Path
                                                                  ) -> None:  # type: ignore[no-untyped-def]
    """A replay keeps ViewFrames (colour bytes, 1/12 of the depth); the recording written
    from them is the one written from the log's fully decoded frames, byte for byte."""
    from dodgelab.export.view import ViewFrame
    from dodgelab.log import open_recording

    assert all(isinstance(f, ViewFrame) for f in smoke_trace.frames)
    full = list(open_recording(SMOKE).iter_frames(decode_rgb="raw"))
    assert len(full) == len(smoke_trace.frames) and full[0].depth_m.shape == (480, 640)
    a = er.write_rrd(smoke_trace, iter(full), tmp_path / "full.rrd", recording_id="r")
    b = er.write_rrd(smoke_trace, iter(smoke_trace.frames), tmp_path / "kept.rrd",
                     recording_id="r")
    assert a.read_bytes() == b.read_bytes()


def test_rows_logged_out_of_time_order_keep_their_ids_as_the_sdk_logs_them(tmp_path: Path
                                                                          ) -> None:
    """Rows logged one by one out of time order (with ties) stay in logging order with
    their own ids, and columns sent unsorted are sorted by time, as the SDK does both."""
    from rerun.chunk import RrdReader

    def log_all(rec) -> None:  # type: ignore[no-untyped-def]
        for t, text in ((3, "c"), (1, "a"), (1, "a2"), (2, "b")):
            rec.set_time("t", sequence=t)
            rec.log("/ev", rr.TextLog(text))
        rec.send_columns("/s", indexes=[rr.TimeColumn("t", sequence=[5, 2, 2, 9])],
                         columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0, 4.0]))

    log = er.ChunkLog(7)
    log_all(log)
    scratch = tmp_path / "s.part"
    # its own recording id: the SDK keeps the time set per thread and recording id
    rec = rr.RecordingStream("dodgelab", recording_id="scratch-unsorted",
                             send_properties=False, batcher_config=er._batcher())
    rec.set_log_time_enabled(False)
    rec.save(scratch)
    log_all(rec)
    rec.flush()
    rec.disconnect()
    ref = er._renumbered(list(RrdReader(scratch).stream()), 7)
    got = log.chunks()
    _assert_same_chunks(got, ref)
    ev = got[0].to_record_batch()
    assert ev.column("t").to_pylist() == [3, 1, 1, 2]
    assert ev.column("TextLog:text").to_pylist() == [["c"], ["a"], ["a2"], ["b"]]
