"""``dodgelab view``: two arms of a smoke trial in one recording, read back; trace.npz."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from dodgelab.export.view import read_trace_npz, write_trace_npz
from dodgelab.runner import replay_batch
from dodgelab.sim.batch import TrialSpec
from dodgelab.sim.replay import run_replay

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"
ARMS = ("uad", "uad-notemporal")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    for arm in ARMS:
        replay_batch([TrialSpec("smoke-0000", LOG, {})], root / arm, planner=arm)
    return root


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-m", "dodgelab.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, check=False, timeout=300)


def test_view_writes_one_recording_with_both_arms(runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "side.rrd"
    r = _cli("view", *(str(runs / a) for a in ARMS), "--trial", "smoke-0000", "--out",
             str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    reader = RrdReader(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    by: dict[str, list] = defaultdict(list)
    for c in reader.stream():
        by[c.entity_path].append(c)
    for arm in ARMS:
        assert f"/{arm}/world/uav/sim_path" in by and f"/{arm}/events" in by
        assert f"/{arm}/metrics/surviving" in by and f"/{arm}/world/plan" in by
    # the flown paths are each arm's own simulation, read back against its trace
    for arm in ARMS:
        tr = read_trace_npz(runs / arm / "smoke-0000" / "trace.npz")
        strip = next(c for c in by[f"/{arm}/world/uav/sim_path"] if c.is_static) \
            .to_record_batch().column("LineStrips3D:strips").to_pylist()[0][0]
        assert np.allclose(np.asarray(strip), tr.sim_p, atol=1e-5)
    name = next(c for c in by["/__properties"]
                if "RecordingInfo:name" in c.to_record_batch().schema.names)
    assert name.to_record_batch().column("RecordingInfo:name").to_pylist()[0] == \
        ["smoke-0000 / uad vs uad-notemporal"]
    # one 3D view with both arms' worlds, no depth cloud
    bp = {}
    for c in reader.stream(store=reader.blueprints()[0]):
        bp.setdefault(c.entity_path, {}).update(c.to_record_batch().to_pylist()[-1])
    world = next(p for p, row in bp.items()
                 if row.get("ViewBlueprint:display_name") == ["World (3D)"])
    query = bp[world + "/ViewContents"]["ViewContents:query"]
    assert {f"+ /{a}/world/**" for a in ARMS} <= set(query)
    assert {f"- /{a}/world/camera/depth/**" for a in ARMS} <= set(query)
    events = next(p for p, row in bp.items() if row.get("ViewBlueprint:display_name") ==
                  ["Events"])
    assert bp[events + "/ViewContents"]["ViewContents:query"] == [f"+ /{a}/events"
                                                                  for a in ARMS]
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == ["trial_time"]
    # each arm's series carries its name and its UAV's colour, so one plot tells them apart
    from dodgelab.export.view import ARM_COLORS

    for i, arm in enumerate(ARMS):
        row = next(c for c in by[f"/{arm}/metrics/distance"] if c.is_static).to_record_batch()
        assert row.column("SeriesLines:names").to_pylist()[0] == \
            [f"{arm}: UAV–projectile distance (m)"]
        r, g, b_ = ARM_COLORS[i]
        assert row.column("SeriesLines:colors").to_pylist()[0] == [(r << 24) | (g << 16) |
                                                                   (b_ << 8) | 255]


def test_view_needs_a_trial_when_ambiguous(runs: Path, tmp_path: Path) -> None:
    r = _cli("view", str(runs / "uad"), "--trial", "nope", "--out", str(tmp_path / "x.rrd"),
             cwd=tmp_path)
    assert r.returncode != 0 and "nope" in r.stderr
    assert not (tmp_path / "x.rrd").exists()


def test_trace_npz_round_trip_and_bytes(tmp_path: Path) -> None:
    tr = run_replay(LOG)
    a = write_trace_npz(tr, tmp_path / "a.npz")
    b = write_trace_npz(tr, tmp_path / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    back = read_trace_npz(a)
    for f in ("sim_t", "sim_p", "projectile_p", "distance"):
        assert np.array_equal(getattr(back, f), getattr(tr, f))
    assert back.events == tr.events and back.trial == tr.trial
    assert [p.surviving for p in back.perception] == [p.surviving for p in tr.perception]
    assert len(back.candidates) == len(tr.candidates)
    acc = [p for p in tr.plans if p.accepted and len(p.positions)]
    got = [p for p in back.plans if p.accepted]
    assert len(got) == len(acc)
    assert all(np.array_equal(x.positions, y.positions) for x, y in zip(got, acc, strict=True))
    assert a.stat().st_size < 2_000_000


def test_trace_npz_keeps_the_baseline_tracks(tmp_path: Path) -> None:
    tr = run_replay(LOG, system="lu2022")
    back = read_trace_npz(write_trace_npz(tr, tmp_path / "lu.npz"))
    want = [(i, th) for i, p in enumerate(tr.perception) for th in p.threats]
    got = [(i, th) for i, p in enumerate(back.perception) for th in p.threats]
    assert want and len(got) == len(want)
    for (i, a), (j, b) in zip(want, got, strict=True):
        assert i == j and a.track_id == b.track_id
        assert np.array_equal(a.track_p, b.track_p) and np.array_equal(np.asarray(a.p), b.p)


def test_report_links_the_side_by_side_command(runs: Path, tmp_path: Path) -> None:
    from dodgelab.report.ablation import build_report, load_results

    results, folders = load_results([runs / a for a in ARMS])
    build_report(results, tmp_path / "rep", "test", list(ARMS), None, runs=folders)
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    line = next(x for x in md.splitlines() if x.startswith("dodgelab view "))
    assert str(runs / "uad" / "smoke-0000") in line
    assert str(runs / "uad-notemporal" / "smoke-0000") in line
    # the command as written works
    args = line.split()[2:]
    args[args.index("--out") + 1] = str(tmp_path / "linked.rrd")
    args.remove("--spawn")
    r = _cli("view", *args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(RrdReader(tmp_path / "linked.rrd").recordings()) == 1


def test_side_by_side_is_byte_identical_across_runs(runs: Path, tmp_path: Path) -> None:
    from dodgelab.export.view import find_arms, write_side_by_side

    arms = find_arms([runs / a for a in ARMS], "smoke-0000")
    a = write_side_by_side(arms, tmp_path / "a.rrd").read_bytes()
    b = write_side_by_side(arms, tmp_path / "b.rrd").read_bytes()
    assert a == b and len(a) > 10_000
