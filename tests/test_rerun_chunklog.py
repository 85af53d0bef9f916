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


def _is_style(chunk) -> bool:  # type: ignore[no-untyped-def]
    return chunk.id[6:22].upper() == f"{er.STYLE_BASE:016X}"


def _style_ids(direct: list, reference: list) -> list:
    """``reference`` (the SDK-logged chunks, renumbered) with the ids the direct chunks'
    style rows carry: a static one-row chunk of a style row is built once per process,
    its ids from its content, ``(STYLE_BASE, n)`` and row ``(STYLE_BASE, 2^40 + n)``
    with n = style_number(path, key). Everything else of such a chunk (path, columns,
    metadata) is compared by :func:`_assert_same_chunks` afterwards; the ids are checked
    here: fixed base, chunk and row id of one number, unique."""
    from rerun.chunk import Chunk

    assert len(direct) == len(reference)
    out, seen = [], set()
    for d, r in zip(direct, reference, strict=True):
        if not _is_style(d):
            out.append(r)
            continue
        assert d.is_static and r.is_static and len(d) == len(r) == 1, d.entity_path
        n = int(d.id[-16:], 16)
        assert n < 2**40 and n not in seen
        seen.add(n)
        row = d.to_record_batch().column(0).cast(pa.binary()).to_pylist()
        assert row == [(er.STYLE_BASE << 64 | (2**40 + n)).to_bytes(16, "big")]
        rb = r.to_record_batch()
        md = dict(rb.schema.metadata)
        md[b"rerun:id"] = d.to_record_batch().schema.metadata[b"rerun:id"]
        out += Chunk.from_record_batch(pa.RecordBatch.from_arrays(
            [er._tuids(er.STYLE_BASE, np.array([2**40 + n], np.uint64)), *rb.columns[1:]],
            schema=pa.schema(list(rb.schema), metadata=md)))
    return out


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
    reference = _style_ids(direct, reference)
    assert sum(map(_is_style, direct)) >= 20
    _assert_same_chunks(direct, reference)
    # and the written files: byte for byte, whichever path built the chunks
    bp = er.default_blueprint(eye=er.side_eye(smoke_trace))
    a = er.write_chunks(direct, tmp_path / "direct.rrd", bp, "smoke-0000-uad")
    b = er.write_chunks(reference, tmp_path / "ref.rrd", bp, "smoke-0000-uad")
    c = er.write_rrd(smoke_trace, iter(smoke_trace.frames), tmp_path / "replay.rrd",
                     recording_id="smoke-0000-uad")
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()
    # decoded from the file: every entity's component and timeline columns, row ids and
    # chunk ids are the SDK-logged ones
    _assert_same_chunks(sorted(RrdReader(c).stream(), key=lambda ch: ch.id),
                        sorted(reference, key=lambda ch: ch.id))


def test_direct_chunks_of_a_hand_built_trace_and_arms(tmp_path: Path) -> None:
    """Camera frames, clears and events (rows logged one by one), and an arm's entity
    prefix and colours, as the SDK logs them."""
    tr = make_trace(8)
    frames = make_frames(8)
    log = er.ChunkLog(int(tr.t0_ns))
    er.log_trace(log, tr, iter(frames))
    direct = log.chunks()
    _assert_same_chunks(direct, _style_ids(direct, er.raw_chunks(tr, iter(frames),
                                                                 tmp_path / "s.part")))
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
    chunks = list(RrdReader(p).stream())
    ids = [c.id for c in chunks if not _is_style(c)]  # the trial's own chunks, in file order
    assert ids == sorted(ids) and ids[0] == "chunk_" + er._tuid(int(tr.t0_ns), 0).hex().upper()
    styles = [c for c in chunks if _is_style(c)]  # the style rows' chunks: static, one row
    assert len(styles) >= 10 and all(c.is_static and len(c) == 1 for c in styles)
    assert len({c.id for c in chunks}) == len(chunks)


def test_batched_samples_and_margins_equal_the_per_candidate_ones(smoke_trace) -> None:  # type: ignore[no-untyped-def]
    """The candidates' samples and margins computed all at once are, bit for bit, those
    of sample_candidate and of the per-time margins (which the hand-ballistics tests
    check)."""
    from dodgelab.export.outputs_mcap import SPHERE_STEP_S, sample_candidate
    from dodgelab.threat.ivory import is_finite_candidate

    tab = er._Candidates(smoke_trace)
    n = len(tab.t_l)
    assert n > 20
    cands = [c for p in smoke_trace.perception for c in p.new_candidates
             if is_finite_candidate(c)]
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


def test_cached_blueprint_chunks_are_the_blueprint_built_anew() -> None:
    """The layout built once per process, with only the eye's rows rebuilt per call (or
    taken from the last calls with the same eye), gives the chunks (ids, columns,
    metadata) of the whole blueprint built from scratch, for two different eyes in turn,
    without an eye, and for arms side by side, each twice."""
    eyes = [rr.blueprint.EyeControls3D(position=[1.0, 2.0, 3.0], look_target=[0.0, 0.5, 1.0],
                                       eye_up=[0.0, 0.0, 1.0]),
            rr.blueprint.EyeControls3D(position=[-4.0, 7.5, 1.25], look_target=[2.0, 0.0, 0.0],
                                       eye_up=[0.0, 0.0, 1.0])]
    cases = [(("",), eyes[0]), (("",), eyes[1]), (("",), None), (("/uad", "/hover"), eyes[1])]
    for roots, eye in cases + cases:  # the second time round from the eyes' cache
        fresh = er._blueprint_log(er.default_blueprint(roots, eye=eye)).chunks()
        cached = er.blueprint_chunks(roots, eye=eye)
        _assert_same_chunks(cached, fresh)
        pos = [c.to_record_batch().column("EyeControls3D:position").to_pylist()
               for c in cached if c.entity_path.endswith("/EyeControls3D")]
        assert len(pos) == (0 if eye is None else 2)
        if eye is not None:
            want = eye.position.as_arrow_array().to_pylist()
            assert all(np.allclose(p[0], want) for p in pos)


def _cols(columns) -> list[tuple[tuple, pa.Array]]:  # type: ignore[no-untyped-def]
    out = []
    for c in columns:
        d = c.component_descriptor()
        out.append(((d.archetype, d.component, d.component_type), c.as_arrow_array()))
    return sorted(out, key=lambda x: x[0])


def _assert_same_columns(got, want) -> None:  # type: ignore[no-untyped-def]
    g, w = _cols(got), _cols(want)
    assert [d for d, _ in g] == [d for d, _ in w]
    for (d, a), (_, b) in zip(g, w, strict=True):
        # Arrow's equals calls NaN unequal to itself: compare the values' reprs too
        assert a.type == b.type and (a.equals(b) or repr(a.to_pylist()) == repr(b.to_pylist())), d


def test_hand_built_columns_are_the_archetypes_columns() -> None:
    """Every column the loggers build with pyarrow (time columns, points with keypoint
    ids, scalars, strips, spheres, transforms, blobs, depth buffers and formats) equals
    what the SDK's archetype classes build from the same values, NaN and empty rows
    included."""
    rng = np.random.default_rng(3)
    clock = er._Clock(None, 1_700_000_000_000_000_000)  # type: ignore[arg-type]
    t = np.sort(rng.uniform(0, 3, 9))
    for got, want in zip(clock.columns(t), [
            rr.TimeColumn("ros_time", timestamp=(np.round(t * 1e9).astype(np.int64)
                                                 + clock.t0).astype("datetime64[ns]")),
            rr.TimeColumn("trial_time", duration=np.round(t * 1e9).astype(np.int64)
                          .astype("timedelta64[ns]"))], strict=True):
        assert got.timeline_name() == want.timeline_name()
        assert got.as_arrow_array().equals(want.as_arrow_array())
    ns = clock.t0 + np.array([5, 1, 9], np.int64)
    got = clock.columns_ns(ns)
    assert got[0].as_arrow_array().equals(rr.TimeColumn("ros_time", timestamp=ns.astype(
        "datetime64[ns]")).as_arrow_array())
    assert got[1].as_arrow_array().equals(rr.TimeColumn("trial_time", duration=(
        ns - clock.t0).astype("timedelta64[ns]")).as_arrow_array())

    y = rng.normal(size=7)
    _assert_same_columns([er._column(rr.Scalars.descriptor_scalars(), pa.array(y))],
                         rr.Scalars.columns(scalars=y))
    p = rng.normal(size=(6, 3))
    p[2] = np.nan
    d = rr.Points3D.descriptor_positions()
    _assert_same_columns([er._column(d, er._vectors(p, d))], rr.Points3D.columns(positions=p))
    n = [3, 0, 2, 1]
    for kind, dim in ((rr.Points3D, 3), (rr.Points2D, 2)):
        pos = rng.normal(size=(6, dim))
        ids = rng.integers(0, 17, 6).astype(np.uint16)
        d = kind.descriptor_positions()
        _assert_same_columns(
            [er._column(d, er._vectors(pos, d), n),
             er._column(kind.descriptor_keypoint_ids(), pa.array(ids), n),
             er._column(kind.descriptor_class_ids(), pa.array(np.zeros(6, np.uint16)), n)],
            kind.columns(positions=pos, keypoint_ids=ids,
                         class_ids=np.zeros(6, np.uint16)).partition(n))
    strips = [rng.normal(size=(k, 3)) for k in (4, 2, 5, 3)]
    rows = [2, 0, 2]
    _assert_same_columns(
        [er._column(rr.LineStrips3D.descriptor_strips(),
                    er._strips_flat(np.concatenate(strips), np.array([4, 2, 5, 3])), rows)],
        rr.LineStrips3D.columns(strips=strips).partition(rows))
    _assert_same_columns([er._column(rr.LineStrips3D.descriptor_strips(),
                                     er._strips_arrow(strips))],
                         rr.LineStrips3D.columns(strips=strips))
    c, r = rng.normal(size=(5, 3)), rng.uniform(0.1, 1.0, 5)
    _assert_same_columns(er._spheres(c, r, [1, 0, 4]), rr.Ellipsoids3D.columns(
        centers=c, half_sizes=np.repeat(r[:, None], 3, axis=1)).partition([1, 0, 4]))
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, :3] = rng.normal(size=(3, 3, 3))  # not symmetric: the layout (column-major) shows
    T[:, :3, 3] = rng.normal(size=(3, 3))
    tr, mat = rr.Transform3D.descriptor_translation(), rr.Transform3D.descriptor_mat3x3()
    _assert_same_columns(
        [er._column(tr, er._vectors(T[:, :3, 3], tr)),
         er._column(mat, er._vectors(T[:, :3, :3].transpose(0, 2, 1).reshape(-1, 9), mat))],
        rr.Transform3D.columns(translation=T[:, :3, 3], mat3x3=T[:, :3, :3]))
    blobs = er._blobs([b"\xff\xd8one", b"", b"three"])
    _assert_same_columns([er._column(rr.EncodedImage.descriptor_blob(), blobs)],
                         rr.EncodedImage.columns(blob=blobs))
    _assert_same_columns([er._column(rr.EncodedDepthImage.descriptor_blob(), blobs)],
                         rr.EncodedDepthImage.columns(blob=blobs))
    depth = [rng.uniform(0, 9, (4, 6)).astype(np.float32),
             rng.uniform(0, 9, (3, 5)).astype(np.float32),
             rng.uniform(0, 9, (4, 6)).astype(np.float32)]
    fmt = [rr.components.ImageFormat(width=m.shape[1], height=m.shape[0],
                                     channel_datatype="U16") for m in depth]
    _assert_same_columns(
        [er._column(rr.DepthImage.descriptor_buffer(), er._depth_mm(depth)),
         er._column(rr.DepthImage.descriptor_format(), er._u16_formats(depth))],
        rr.DepthImage.columns(buffer=er._depth_mm(depth), format=fmt))


def test_cached_style_rows_are_the_archetypes_rows() -> None:
    """A style row converted once (_style) has the archetype's component batches, and a
    second call with other fields is not served the first one's."""
    cases = [(rr.Points3D, dict(colors=[[1, 2, 3]], radii=[0.12])),
             (rr.Points3D, dict(colors=[[1, 2, 4]], radii=[0.12])),
             (rr.Points2D, dict(colors=[(255, 220, 0)], radii=[3.0], show_labels=False)),
             (rr.Ellipsoids3D, dict(colors=[(255, 60, 160, 90)], line_radii=[0.004],
                                    fill_mode=rr.components.FillMode.TransparentFillMajorWireframe)),
             (rr.EncodedImage, dict(media_type="image/jpeg")),
             (rr.DepthImage, dict(meter=1000.0, colormap="turbo")),
             (rr.EncodedDepthImage, dict(media_type="image/png", meter=1000.0,
                                         colormap="turbo"))]
    for kind, fields in cases + cases:
        want = [(b.component_descriptor(), b.as_arrow_array())
                for b in kind.from_fields(**fields).as_component_batches()]
        _assert_same_columns(er._style(kind, **fields).as_component_batches(),
                             [er._Col(d, a) for d, a in want if a is not None])
    series = rr.SeriesLines(colors=[[9, 8, 7]], names=["arm: distance"])
    _assert_same_columns(
        er._style(rr.SeriesLines, colors=[[9, 8, 7]], names=["arm: distance"])
        .as_component_batches(),
        [er._Col(b.component_descriptor(), b.as_arrow_array())
         for b in series.as_component_batches()])


def test_valid_points_all_rows_at_once_and_ragged() -> None:
    """The finite, valid points of every row and their indices, as a row-by-row loop finds
    them: rows of one length at once, ragged rows one by one, NaN and ±inf dropped."""
    rng = np.random.default_rng(5)
    for lengths in ([17, 17, 17, 17], [17, 5, 0, 17]):
        arrays = [rng.normal(size=(m, 3)) for m in lengths]
        valid = [rng.random(m) < 0.7 for m in lengths]
        for a in arrays:
            if len(a) > 3:
                a[1, 2], a[3, 0] = np.nan, np.inf
        pos, ids, n = er._valid_points(arrays, valid, 3)
        ref = [np.flatnonzero(v & np.all(np.isfinite(a), axis=1))
               for a, v in zip(arrays, valid, strict=True)]
        assert list(n) == [len(r) for r in ref]
        assert np.array_equal(ids, np.concatenate(ref))
        assert np.array_equal(pos, np.concatenate([a[r] for a, r in zip(arrays, ref,
                                                                       strict=True)]))
        flat = [a.reshape(-1) for a in arrays]  # flat vectors are reshaped to (m, 3)
        assert np.array_equal(er._valid_points(flat, valid, 3)[0], pos)


def test_gather_copies_the_selected_segments_in_order() -> None:
    """Segments picked in any order, repeated or empty, equal slicing and concatenating."""
    rng = np.random.default_rng(7)
    lens = np.array([3, 0, 5, 1, 4])
    off = np.concatenate([[0], np.cumsum(lens)])
    for flat in (rng.normal(size=(13, 3)).astype(np.float32), rng.normal(size=13)):
        for sel in ([4, 0, 0, 2, 1, 3], [], [1, 1]):
            got, n = er._gather(flat, off, np.array(sel, np.int64))
            want = [flat[off[s]:off[s + 1]] for s in sel]
            assert list(n) == [lens[s] for s in sel] and got.dtype == flat.dtype
            assert np.array_equal(got, np.concatenate(want) if want else flat[:0])


def test_finite_candidates_at_once_are_is_finite_candidate() -> None:
    """The all-at-once finiteness test agrees with is_finite_candidate one by one: NaN and
    ±inf anywhere, T_s ≤ 0, and (one by one then) a malformed release state."""
    from types import SimpleNamespace

    from dodgelab.threat.ivory import finite_candidates, is_finite_candidate

    rng = np.random.default_rng(9)
    cands = []
    for i in range(60):
        p0, v0 = rng.normal(size=3), rng.normal(size=3)
        t = [rng.uniform(0, 2), rng.uniform(-0.1, 0.8), rng.uniform(0, 2)]
        if i % 7 == 1:
            p0[i % 3] = np.nan
        if i % 11 == 2:
            v0[0] = np.inf
        if i % 13 == 3:
            t[i % 3] = -np.inf
        cands.append(SimpleNamespace(p0=p0, v0=v0, t_release_s=t[0], survival_s=t[1],
                                     created_s=t[2]))
    want = [is_finite_candidate(c) for c in cands]
    assert 0 < sum(want) < len(want)
    assert finite_candidates(cands) == want
    cands[5].p0 = np.zeros(4)  # malformed: every candidate is then tested on its own
    want = [is_finite_candidate(c) for c in cands]
    assert finite_candidates(cands) == want and not want[5]


def test_style_chunks_are_shared_by_recordings_and_numbered_from_their_content() -> None:
    """A style row's chunk is one object for every recording of the process (two trials
    with different t0), numbered by the first 5 bytes of the SHA-256 of its path and key
    (computed here with hashlib directly); the trials' own chunks keep their own ids."""
    import dataclasses
    import hashlib

    a = make_trace(6)
    b = dataclasses.replace(a, t0_ns=int(a.t0_ns) + 123_456_789)
    logs = []
    for tr in (a, b):
        log = er.ChunkLog(int(tr.t0_ns))
        er.log_trace(log, tr, iter(make_frames(6)))
        logs.append((log, log.chunks()))
    (la, ca), (lb, cb) = logs
    sa = {c.entity_path: c for c in ca if _is_style(c)}
    sb = {c.entity_path: c for c in cb if _is_style(c)}
    assert len(sa) >= 10 and sa.keys() == sb.keys()
    assert all(sa[p] is sb[p] for p in sa)  # built once, the same chunk
    keys = {(path, la._keys[first]) for first, path, times, _, numbers in la._built()
            if first in la._keys and not times and len(numbers) == 1}
    assert {p for p, _ in keys} == set(sa)
    for path, key in keys:
        n = int.from_bytes(hashlib.sha256(f"{path}\n{key}".encode()).digest()[:5], "big")
        assert er.style_number(path, key) == n
        assert sa[path].id[6:].upper() == f"{er.STYLE_BASE:016X}{n:016X}"
    own_a = [c.id for c in ca if not _is_style(c)]
    own_b = [c.id for c in cb if not _is_style(c)]
    assert own_a[0].upper().endswith(er._tuid(int(a.t0_ns), 0).hex().upper())
    assert own_b[0].upper().endswith(er._tuid(int(b.t0_ns), 0).hex().upper())


@pytest.mark.parametrize("log, planner, system", [("smoke-0000", "hover", "papt-uad"),
                                                  ("smoke-0001", None, "lu2022")])
def test_direct_chunks_of_a_hover_and_a_baseline_replay(log: str, planner: str | None,
                                                        system: str, tmp_path: Path) -> None:
    """The same on a replay that plans nothing and on the baseline (its tracks,
    predictions and boxes): every chunk's columns and metadata are the SDK-logged ones,
    the style rows' chunks with their content ids."""
    tr = run_replay(SMOKE.with_name(f"{log}.mcap"), planner=planner, keypoints="recorded",
                    keep_frames=True, system=system)
    frames = list(tr.frames)
    direct = er.ChunkLog(int(tr.t0_ns))
    er.log_trace(direct, tr, iter(frames))
    got = direct.chunks()
    _assert_same_chunks(got, _style_ids(got, er.raw_chunks(tr, iter(frames),
                                                           tmp_path / "s.part")))
    if system == "lu2022":
        assert {"/world/baseline/tracks", "/world/camera/image/baseline_boxes"} <= {
            c.entity_path for c in got}
