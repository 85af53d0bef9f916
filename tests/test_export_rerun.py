"""replay.rrd from a hand-built ReplayTrace and synthetic 640x480 frames."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader
from test_export_outputs import make_frames, make_trace

from dodgelab.export import rerun as er
from dodgelab.export.outputs_mcap import SPHERE_STEP_S, sample_candidate
from dodgelab.sim.trace import ReplayTrace
from dodgelab.types import COCO17, COCO17_EDGES

N_FRAMES = 10
RID = "smoke_001-uad-seed0"


@pytest.fixture(scope="module")
def trace() -> ReplayTrace:
    return make_trace(N_FRAMES)


@pytest.fixture(scope="module")
def rrd(trace: ReplayTrace, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rrd") / "replay.rrd"
    return er.write_rrd(trace, iter(make_frames(N_FRAMES)), out, recording_id=RID)


@pytest.fixture(scope="module")
def chunks(rrd: Path) -> dict[str, list]:
    by: dict[str, list] = defaultdict(list)
    for ch in RrdReader(rrd).stream():
        by[ch.entity_path].append(ch)
    return by


def _column(chs: list, name: str) -> list:
    """The values of column ``name`` over the temporal chunks, in ros_time order."""
    rows = []
    for ch in chs:
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        t = rb.column("ros_time").cast("int64").to_pylist()
        rows += zip(t, rb.column(name).to_pylist(), strict=True)
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def _rows(chs: list) -> int:
    return sum(c.num_rows for c in chs if not c.is_static)


def test_recording_and_blueprint(rrd: Path) -> None:
    r = RrdReader(rrd)
    recs = r.recordings()
    assert [(s.application_id, s.recording_id) for s in recs] == [("dodgelab", RID)]
    assert len(r.blueprints()) == 1
    assert not list(rrd.parent.glob("*.part"))


def test_expected_entities(chunks: dict[str, list]) -> None:
    expected = {
        "/world", "/world/uav/sim", "/world/uav/sim_path", "/world/uav/recorded",
        "/world/projectile", "/world/projectile_path", "/world/goal", "/world/plan",
        "/world/people", "/world/people/1/joints", "/world/closest_approach",
        "/world/candidates/surviving", "/world/candidates/pruned", "/world/candidates/envelopes",
        "/world/camera", "/world/camera/image", "/world/camera/image/rgb",
        "/world/camera/image/keypoints/0",
        "/world/camera/depth", "/world/camera/depth/image",
        "/metrics/distance", "/metrics/surviving", "/metrics/solve_ms", "/metrics/risk_margin",
        "/events",
    }
    assert expected <= set(chunks)


def test_counts_and_values(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    assert np.allclose(np.concatenate(_column(chunks["/metrics/distance"], "Scalars:scalars")),
                       trace.distance)
    assert _rows(chunks["/world/uav/sim"]) == len(trace.sim_t)
    assert _rows(chunks["/world/projectile"]) == len(trace.projectile_t)
    assert _rows(chunks["/metrics/solve_ms"]) == len(trace.plans)
    assert _rows(chunks["/metrics/surviving"]) == len(trace.perception)
    accepted = [p for p in trace.plans if p.accepted]
    strips = _column(chunks["/world/plan"], "LineStrips3D:strips")
    assert len(strips) == len(accepted)
    assert np.allclose(np.asarray(strips[0][0]), accepted[0].positions, atol=1e-6)
    assert _rows(chunks["/world/camera/image/rgb"]) == N_FRAMES
    assert _rows(chunks["/world/camera/depth/image"]) == -(-N_FRAMES // er.DEPTH_EVERY)
    assert _rows(chunks["/events"]) == sum(v is not None for v in trace.events.values())
    # the valid joints (joint 3 is not), as keypoints of class 0 without labels
    ids = _column(chunks["/world/people/1/joints"], "Points3D:keypoint_ids")
    assert len(ids) == len(trace.perception)
    assert ids[0] == [i for i in range(17) if i != 3]
    assert _column(chunks["/world/people/1/joints"], "Points3D:class_ids")[0] == [0] * 16
    assert _static(chunks["/world/people/1/joints"], "Points3D:show_labels") == [False]
    assert _static(chunks["/world/camera/image/keypoints/0"], "Points2D:show_labels") == [False]
    assert _rows(chunks["/world/camera"]) == N_FRAMES  # a camera pose per frame


def test_candidate_envelopes(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    first = next(p for p in trace.perception if p.new_candidates)
    half = _column(chunks["/world/candidates/envelopes"], "Ellipsoids3D:half_sizes")
    centers = _column(chunks["/world/candidates/envelopes"], "Ellipsoids3D:centers")
    traj = _column(chunks["/world/candidates/surviving"], "LineStrips3D:strips")
    # the first row shows exactly the first step's candidates (all released by then)
    assert len(traj[0]) == len(first.new_candidates)
    smp = [sample_candidate(trace, c, SPHERE_STEP_S) for c in first.new_candidates]
    assert np.allclose(np.asarray(half[0])[:, 0], np.concatenate([s.radii for s in smp]),
                       atol=1e-6)
    assert np.allclose(np.asarray(centers[0]), np.concatenate([s.positions for s in smp]),
                       atol=1e-5)
    assert smp[0].radii[-1] > smp[0].radii[0] > trace.safety_radius_m  # the ivory grows
    # every candidate has expired by the last row
    assert traj[-1] in (None, [])


def test_image_is_jpeg_of_the_frame(chunks: dict[str, list]) -> None:
    blobs = _column(chunks["/world/camera/image/rgb"], "EncodedImage:blob")
    img = cv2.imdecode(np.frombuffer(bytes(blobs[0][0]), np.uint8), cv2.IMREAD_COLOR)
    ref = make_frames(1)[0].rgb
    assert img.shape == (480, 640, 3)
    assert np.abs(img[..., ::-1].astype(int) - ref.astype(int)).mean() < 8
    assert len(bytes(blobs[0][0])) < 640 * 480  # compressed, not raw
    # depth: uint16 mm of every DEPTH_STRIDE-th pixel, in the shape its format says
    buf = _column(chunks["/world/camera/depth/image"], "DepthImage:buffer")[0][0]
    fmt = _column(chunks["/world/camera/depth/image"], "DepthImage:format")[0][0]
    d = make_frames(1)[0].depth_m[::er.DEPTH_STRIDE, ::er.DEPTH_STRIDE]
    mm = np.frombuffer(bytes(buf), np.uint16).reshape(fmt["height"], fmt["width"])
    assert mm.shape == d.shape
    ref = np.clip(np.round(np.nan_to_num(d).astype(float) * 1000), 0, 65535)
    assert np.abs(mm - ref).max() <= 1 and mm.max() > 1000  # to the mm


def test_without_frames_or_camera(tmp_path: Path) -> None:
    tr = make_trace(6)
    tr.camera_K = None
    p = er.write_rrd(tr, None, tmp_path / "r.rrd")
    paths = {c.entity_path for c in RrdReader(p).stream()}
    assert "/world/uav/sim" in paths and "/world/camera/image/keypoints/0" in paths
    assert not paths & {"/world/camera", "/world/camera/image", "/world/camera/image/rgb",
                        "/world/camera/depth", "/world/camera/depth/image"}
    p2 = er.write_rrd(tr, None, tmp_path / "r2.rrd")
    assert RrdReader(p).recordings()[0].recording_id != RrdReader(p2).recordings()[0].recording_id


def test_failure_leaves_no_file(tmp_path: Path) -> None:
    def frames():
        yield from make_frames(2)
        raise RuntimeError("decoder died")

    out = tmp_path / "r.rrd"
    with pytest.raises(RuntimeError, match="decoder died"):
        er.write_rrd(make_trace(4), frames(), out, recording_id="x")
    assert list(tmp_path.iterdir()) == []


def _static(chs: list, name: str) -> object:
    return next(c.to_record_batch().column(name).to_pylist()[-1] for c in chs
                if c.is_static and name in c.to_record_batch().schema.names)


def test_named_recording_starting_at_t0(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    assert _static(chunks["/__properties"], "RecordingInfo:name") == \
        ["smoke_001 / papt-uad / uad"]
    assert _static(chunks["/__properties"], "RecordingInfo:start_time") == [trace.t0_ns]


def test_skeleton_context_has_the_coco_edges(chunks: dict[str, list]) -> None:
    for path in ("/world/people", "/world/camera/image/keypoints"):
        ctx = _static(chunks[path], "AnnotationContext:context")[0]
        person = ctx[0]["class_description"]
        assert person["info"]["id"] == 0
        assert [(e["keypoint0"], e["keypoint1"]) for e in person["keypoint_connections"]] \
            == [tuple(e) for e in COCO17_EDGES]
        assert [k["label"] for k in person["keypoint_annotations"]] == list(COCO17)


def _blueprint(rrd: Path) -> dict[str, dict]:
    """Entity path -> latest row of every blueprint entity."""
    r = RrdReader(rrd)
    out: dict[str, dict] = {}
    for c in r.stream(store=r.blueprints()[0]):
        out.setdefault(c.entity_path, {}).update(c.to_record_batch().to_pylist()[-1])
    return out


def _views(bp: dict[str, dict]) -> dict[str, dict]:
    """Display name -> {id, origin, query, kind}."""
    out = {}
    for path, row in bp.items():
        if path.startswith("/view/") and "ViewBlueprint:display_name" in row:
            out[row["ViewBlueprint:display_name"][0]] = {
                "id": path.removeprefix("/"), "kind": row["ViewBlueprint:class_identifier"][0],
                "query": bp.get(path + "/ViewContents", {}).get("ViewContents:query")}
    return out


def test_blueprint_explains_the_dodge(rrd: Path) -> None:
    bp = _blueprint(rrd)
    views = _views(bp)
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == ["trial_time"]
    world, cloud = views["World (3D)"], views["Depth cloud"]
    tubes = views["Ivory tubes (all)"]
    assert world["kind"] == cloud["kind"] == tubes["kind"] == "3D"
    assert "- /world/camera/depth/**" in world["query"]  # no depth cloud in the 3D view
    assert "- /world/candidates/envelopes" in world["query"]  # nor every ivory tube
    assert "+ /world/camera/depth/**" in cloud["query"]
    assert "+ /world/candidates/**" in tubes["query"]
    tabs = next(r for r in bp.values() if r.get("ContainerBlueprint:active_tab"))
    assert tabs["ContainerBlueprint:contents"] == [world["id"], tubes["id"], cloud["id"]]
    assert tabs["ContainerBlueprint:active_tab"] == [world["id"]]  # the others are hidden
    # the 3D eye looks from the side at the midpoint of the thrower and the UAV's start
    eye = bp["/" + world["id"] + "/EyeControls3D"]
    target = np.asarray(eye["EyeControls3D:look_target"][0])
    assert np.asarray(eye["EyeControls3D:position"][0])[2] > target[2]
    assert views["Depth"]["kind"] == views["Camera"]["kind"] == "2D"
    for name, leaf in (("UAV–projectile distance (m)", "distance"), ("Risk margin (m)",
                       "risk_margin"), ("Surviving candidates", "surviving"),
                       ("Solve time (ms)", "solve_ms")):
        assert views[name]["kind"] == "TimeSeries"
        assert views[name]["query"] == [f"+ /metrics/{leaf}"]


def _times(chs: list) -> list[int]:
    return sorted(t for c in chs if not c.is_static
                  for t in c.to_record_batch().column("trial_time").cast("int64").to_pylist())


def test_time_series_from_the_first_frame(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    first = round(trace.perception[0].t_visible_s * 1e9)
    assert _times(chunks["/metrics/surviving"])[0] == first
    assert _times(chunks["/metrics/distance"])[0] == round(trace.distance_t[0] * 1e9)
    margin = _times(chunks["/metrics/risk_margin"])
    first_cand = next(p for p in trace.perception if p.new_candidates)
    assert margin and margin[0] == round(first_cand.t_visible_s * 1e9)


def test_risk_margin_against_hand_ballistics(trace: ReplayTrace) -> None:
    """Closed form: p(θ) = p0 + v0 θ + ½ g θ², R = αθ² + βθ + γ, margin = ‖u − p‖ − R − R_s
    over the candidates with t_l < t < t_l + T_s, u the simulated UAV at t (here x = 0.3 t,
    z = 1.5 by construction of the trace)."""
    t = trace.perception[-1].t_visible_s
    a, b, g = trace.ivory
    u = np.array([0.3 * t, 0.0, 1.5])
    best = np.inf
    for c in [c for p in trace.perception if p.t_visible_s <= t for c in p.new_candidates]:
        th = t - c.t_release_s
        if not 0 < th < c.survival_s:
            continue
        p = c.p0 + c.v0 * th + 0.5 * np.array([0, 0, -9.81]) * th**2
        best = min(best, np.linalg.norm(u - p) - (a * th**2 + b * th + g) - trace.safety_radius_m)
    assert np.isfinite(best)
    assert er.risk_margin(trace, t) == pytest.approx(best, abs=1e-3)
    assert np.isnan(er.risk_margin(trace, trace.perception[0].t_visible_s))  # none yet


def test_surviving_and_pruned_candidates(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    """Each row splits the shown candidates by eq. 7 at the row's time, counted by hand."""
    rows = defaultdict(dict)
    for leaf in ("surviving", "pruned"):
        for c in chunks[f"/world/candidates/{leaf}"]:
            if c.is_static:
                continue
            rb = c.to_record_batch()
            for t, v in zip(rb.column("trial_time").cast("int64").to_pylist(),
                            rb.column("LineStrips3D:strips").to_pylist(), strict=True):
                rows[t][leaf] = len(v or [])
    seen = [(p.t_visible_s, c) for p in trace.perception for c in p.new_candidates]
    assert any(r.get("pruned") for r in rows.values())  # expired ones fade before going
    edges = [x for _, c in seen for x in (c.t_release_s, c.t_release_s + c.survival_s,
                                          c.t_release_s + c.survival_s + er.FADE_S)]
    for t_ns, r in rows.items():
        t = t_ns / 1e9
        if min(abs(t - x) for x in edges) < 1e-6:
            continue  # a row on a boundary: which side is a matter of rounding
        shown = [c for tv, c in seen if tv <= t + 1e-9
                 and t < c.t_release_s + c.survival_s + er.FADE_S - 1e-9]
        live = [c for c in shown if c.t_release_s < t < c.t_release_s + c.survival_s]
        assert r.get("surviving", 0) == len(live), t
        assert r.get("pruned", 0) == len(shown) - len(live), t


def test_closest_approach_marker(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    seg = np.asarray(_static(chunks["/world/closest_approach"], "LineStrips3D:strips")[0])
    t = trace.events["closest_approach"]
    assert np.allclose(seg[0], [0.3 * t, 0.0, 1.5], atol=1e-4)
    assert np.allclose(seg[1], [4.0 - 3.0 * t, 0.1 * t, 1.6 + 2.0 * t - 4.905 * t**2],
                       atol=1e-4)


def _messages(path: Path) -> list[tuple[int, bytes]]:
    """The RRD stream's messages (kind, payload) up to and without the footer."""
    b = path.read_bytes()
    off, out = 12, []
    while off + 16 <= len(b):
        kind, n = struct.unpack_from("<QQ", b, off)
        if kind == 0:
            break
        out.append((kind, b[off + 16:off + 16 + n]))
        off += 16 + n
    return out


def test_two_runs_write_the_same_file(trace: ReplayTrace, rrd: Path, tmp_path: Path) -> None:
    again = er.write_rrd(trace, iter(make_frames(N_FRAMES)), tmp_path / "again.rrd",
                         recording_id=RID)
    a, b = _messages(rrd), _messages(again)
    assert len(a) > 40 and a == b  # every store-info, chunk and blueprint message
    assert rrd.read_bytes() == again.read_bytes()  # and the footer: the whole file
    assert [s.recording_id for s in RrdReader(rrd).blueprints()] == \
        [s.recording_id for s in RrdReader(again).blueprints()]


def _footer_manifests(data: bytes) -> list[list]:
    tail = len(data) - 32
    foff, flen = struct.unpack_from("<QQ", data, tail)
    return [er._pb_fields(raw) for _, _, raw in er._pb_fields(data[foff:foff + flen])]


def test_canonical_footer_reads_back(rrd: Path) -> None:
    """The rewritten footer is what the SDK's footer reader (LazyStore) indexes from: it
    finds every chunk of the whole-file scan, schemas sorted, manifests by store id."""
    data = rrd.read_bytes()
    assert er.canonical_footer(data) == data  # idempotent
    r = RrdReader(rrd)
    lazy = {c.id for c in r.store().stream()}
    assert lazy == {c.id for c in RrdReader(rrd).stream()} and len(lazy) > 30
    assert {c.id for c in r.store(store=r.blueprints()[0]).stream()} == \
        {c.id for c in r.stream(store=r.blueprints()[0])}
    import pyarrow as pa
    stores = []
    for m in _footer_manifests(data):
        f = {num: raw for num, _, raw in m}
        names = pa.ipc.open_stream(er._pb_fields(f[2])[0][2]).schema.names
        assert names == sorted(names) and len(names) > 40
        assert len(f[3]) == 32  # the SDK's SHA-256 of the sorted schema, kept
        stores.append(f[1])
    assert len(stores) == 2 and stores == sorted(stores)
    assert struct.unpack_from("<I", data, len(data) - 16)[0] == xxh32_reference(
        data[len(data) - 32 - struct.unpack_from("<Q", data, len(data) - 24)[0]:len(data) - 32],
        er.RRD_FOOTER_SEED)


XXH_P = (2654435761, 2246822519, 3266489917, 668265263, 374761393)
M32 = 0xFFFFFFFF


def rotl(x: int, r: int) -> int:
    return ((x << r) | (x >> (32 - r))) & M32


def xxh32_reference(data: bytes, seed: int) -> int:
    """xxHash32 of ``data``, the published XXH32 algorithm in plain Python (the compiled
    copy in export/rerun.py is checked against it)."""
    p1, p2, p3, p4, p5 = XXH_P
    n, i = len(data), 0
    if n >= 16:
        v = [(seed + p1 + p2) & M32, (seed + p2) & M32, seed & M32, (seed - p1) & M32]
        words = struct.unpack_from(f"<{(n // 16) * 4}I", data)
        for j in range(0, len(words), 4):
            v = [rotl((v[k] + words[j + k] * p2) & M32, 13) * p1 & M32 for k in range(4)]
        h = (rotl(v[0], 1) + rotl(v[1], 7) + rotl(v[2], 12) + rotl(v[3], 18)) & M32
        i = (n // 16) * 16
    else:
        h = (seed + p5) & M32
    h = (h + n) & M32
    while i + 4 <= n:
        h = rotl((h + struct.unpack_from("<I", data, i)[0] * p3) & M32, 17) * p4 & M32
        i += 4
    while i < n:
        h = rotl((h + data[i] * p5) & M32, 11) * p1 & M32
        i += 1
    h ^= h >> 15
    h = h * p2 & M32
    h ^= h >> 13
    h = h * p3 & M32
    return h ^ (h >> 16)


def test_xxh32_known_values() -> None:
    """Reference values of the XXH32 specification's test vectors."""
    assert xxh32_reference(b"", 0) == 0x02CC5D05
    assert xxh32_reference(b"a", 0) == 0x550D7456
    assert xxh32_reference(b"abc", 0) == 0x32D153FF
    assert xxh32_reference(b"Nobody inspects the spammish repetition", 0) == 0xE2293B2F
    assert er.xxh32_fast(b"Nobody inspects the spammish repetition", 0) == 0xE2293B2F


def test_compiled_xxh32_matches_the_reference() -> None:
    rng = np.random.default_rng(3)
    for n in (0, 1, 3, 4, 15, 16, 17, 31, 64, 1000, 4099):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        for seed in (0, er.RRD_FOOTER_SEED, 2**32 - 1):
            assert er.xxh32_fast(data, seed) == xxh32_reference(data, seed), (n, seed)


@pytest.mark.skipif(shutil.which("rerun") is None, reason="rerun CLI not installed")
def test_rerun_cli_verify_and_compare(trace: ReplayTrace, rrd: Path, tmp_path: Path) -> None:
    env = dict(os.environ, RERUN_ANALYTICS="0", XDG_CONFIG_HOME=str(tmp_path / "cfg"))
    r = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       env=env, check=False, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    # the same trace and recording id give the same recording
    again = er.write_rrd(trace, iter(make_frames(N_FRAMES)), tmp_path / "again.rrd",
                         recording_id=RID)
    r = subprocess.run(["rerun", "rrd", "compare", str(rrd), str(again)], capture_output=True,
                       text=True, env=env, check=False, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_nearest_threat_is_the_one_setting_the_risk_margin(trace: ReplayTrace,
                                                           chunks: dict[str, list]) -> None:
    """At each row the emphasised tube belongs to the surviving candidate with the least
    ‖u − p‖ − R − R_s, found by hand ballistics (as in the risk-margin test)."""
    a, b, g = trace.ivory
    seen = [(p.t_visible_s, c) for p in trace.perception for c in p.new_candidates]
    rows = 0
    for ch in chunks["/world/nearest_threat/trajectory"]:
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        for t_ns, strips in zip(rb.column("trial_time").cast("int64").to_pylist(),
                                rb.column("LineStrips3D:strips").to_pylist(), strict=True):
            t = t_ns / 1e9
            if not 0.0 <= t <= trace.sim_t[-1]:
                continue
            u = np.array([0.3 * t, 0.0, 1.5])
            best, arg = np.inf, None
            for tv, c in seen:
                th = t - c.t_release_s
                if tv > t + 1e-9 or not 0 < th < c.survival_s:
                    continue
                p = c.p0 + c.v0 * th + 0.5 * np.array([0, 0, -9.81]) * th**2
                m = np.linalg.norm(u - p) - (a * th**2 + b * th + g) - trace.safety_radius_m
                if m < best:
                    best, arg = m, c
            assert arg is not None
            ref = sample_candidate(trace, arg, er.RRD_TRAJ_STEP_S).positions
            assert np.allclose(np.asarray(strips[0]), ref, atol=1e-5), t
            rows += 1
    assert rows >= 3


def test_side_eye_geometry(trace: ReplayTrace) -> None:
    eye = er.side_eye(trace)
    assert eye is not None
    J = next(np.asarray(J)[np.asarray(v, bool)] for p in trace.perception
             for _, J, v in p.joints)
    mid = 0.5 * (J.mean(axis=0) + trace.sim_p[0])
    pos = np.asarray(eye.position.as_arrow_array().to_pylist()[0])
    tgt = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0])
    assert np.allclose(tgt, mid)
    axis = (trace.sim_p[0] - J.mean(axis=0)) * [1, 1, 0]
    off = pos - mid
    cos = np.dot(off[:2], axis[:2]) / np.linalg.norm(off[:2]) / np.linalg.norm(axis[:2])
    assert abs(cos) < 1e-5  # perpendicular to thrower–UAV (float32 in the blueprint)
    assert np.linalg.norm(off[:2]) == pytest.approx(max(5.0, 2 * np.linalg.norm(axis)), rel=1e-5)
    assert off[2] == pytest.approx(1.0, rel=1e-5)
