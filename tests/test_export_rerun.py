"""replay.rrd from a hand-built ReplayTrace and synthetic 640x480 frames."""

from __future__ import annotations

import os
import shutil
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
        "/world/people/1/skeleton", "/world/people/1/joints",
        "/world/candidates/trajectories", "/world/candidates/envelopes",
        "/world/camera", "/world/camera/image", "/world/camera/image/rgb",
        "/world/camera/image/keypoints", "/world/camera/image/skeleton",
        "/world/camera/depth", "/world/camera/depth/image",
        "/metrics/distance", "/metrics/surviving", "/metrics/solve_ms", "/events",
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
    # one skeleton segment per COCO edge whose joints are both valid (joint 3 is not)
    seg = _column(chunks["/world/people/1/skeleton"], "LineStrips3D:strips")
    assert len(seg) == len(trace.perception) and len(seg[0]) == 15


def test_candidate_envelopes(trace: ReplayTrace, chunks: dict[str, list]) -> None:
    first = next(p for p in trace.perception if p.new_candidates)
    half = _column(chunks["/world/candidates/envelopes"], "Ellipsoids3D:half_sizes")
    centers = _column(chunks["/world/candidates/envelopes"], "Ellipsoids3D:centers")
    traj = _column(chunks["/world/candidates/trajectories"], "LineStrips3D:strips")
    # the first row shows exactly the first step's candidates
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


def test_without_frames_or_camera(tmp_path: Path) -> None:
    tr = make_trace(6)
    tr.camera_K = None
    p = er.write_rrd(tr, None, tmp_path / "r.rrd")
    paths = {c.entity_path for c in RrdReader(p).stream()}
    assert "/world/uav/sim" in paths and "/world/camera/image/keypoints" in paths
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


@pytest.mark.skipif(shutil.which("rerun") is None, reason="rerun CLI not installed")
def test_rerun_cli_verify_and_compare(trace: ReplayTrace, rrd: Path, tmp_path: Path) -> None:
    env = dict(os.environ, RERUN_ANALYTICS="0", XDG_CONFIG_HOME=str(tmp_path / "cfg"))
    r = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       env=env, check=False, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    # the same trace and recording id give the same recording (chunk ids aside)
    again = er.write_rrd(trace, iter(make_frames(N_FRAMES)), tmp_path / "again.rrd",
                         recording_id=RID)
    r = subprocess.run(["rerun", "rrd", "compare", str(rrd), str(again)], capture_output=True,
                       text=True, env=env, check=False, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
