"""Closed-loop replay on the committed smoke logs: scoring, events, determinism, outputs."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cliout import message_lines

from dodgelab.config import Config
from dodgelab.log.mcapio import ScanState, scan_mcap
from dodgelab.log.writer import McapBagWriter
from dodgelab.metrics.result import build_result
from dodgelab.runner import replay_batch
from dodgelab.sim.batch import collect_trials, replay_to_dir, validate_result
from dodgelab.sim.replay import run_replay as _run_replay


class Outcome:
    """A replay's trace and its result.json dict."""

    def __init__(self, trace):
        self.trace = trace
        self.result = build_result(trace)


def run_replay(*args, **kw) -> Outcome:
    return Outcome(_run_replay(*args, **kw))

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke"
LOGS = sorted(SMOKE.glob("*.mcap"))
PLANNERS = ("hover", "uad", "uad-notemporal", "uad-nospatial")

pytestmark = pytest.mark.skipif(not LOGS, reason="sample logs missing")


@pytest.fixture(scope="module")
def results():
    return {(log.stem, pl): run_replay(log, planner=pl) for log in LOGS for pl in PLANNERS}


def test_hover_fails_every_trial_aimed_at_the_uav(results):
    for log in LOGS:
        r = results[(log.stem, "hover")].result
        assert r["scoring"]["available"] and r["success"] is False, (log.stem, r["d_min_m"])
        assert r["d_min_m"] < Config().scoring.collision_distance_m


def test_uad_dodges_more_than_no_dodge_and_no_spatial_tube(results):
    """Three trials cannot order uad and uad-notemporal (their held-out comparison, with
    intervals, is the README's ablation30 table: at α = 2 the wider tube leaves
    smoke-0001's flying UAV a plan_unsafe 0.36 m that uad-notemporal passes at 0.50 m);
    dodging must beat not dodging, and the spatial tube must not lose dodges."""
    wins = {pl: sum(bool(results[(lg.stem, pl)].result["success"]) for lg in LOGS)
            for pl in PLANNERS}
    assert wins["uad"] >= wins["uad-nospatial"]
    assert wins["uad"] > wins["hover"]


def test_events_ordered_as_physics_demands(results):
    for log in LOGS:
        r = results[(log.stem, "uad")].result
        ev = r["events"]
        validate_result(r)
        assert ev["risk_detected"] is not None and ev["closest_approach"] is not None
        assert ev["risk_detected"] < ev["closest_approach"]
        assert ev["first_keypoint"] <= ev["throw_detected"] <= ev["risk_detected"]
        if ev["plan_start"] is not None:
            assert ev["plan_start"] >= ev["risk_detected"]
        c = r["candidates"]
        assert c["t_release_min_s"] <= ev["release"] <= c["t_release_max_s"]
        assert ev["projectile_first_visible"] >= ev["release"] - 1e-3


def test_flown_path_equals_recorded_until_the_trigger(results):
    for log in LOGS:
        tr = results[(log.stem, "uad")].trace
        t_trig = tr.events["plan_start"] or tr.events["risk_detected"]
        before = tr.sim_t < t_trig
        np.testing.assert_array_equal(tr.sim_p[before], tr.recorded_p[tr.recorded_t < t_trig])
        hov = results[(log.stem, "hover")].trace
        np.testing.assert_allclose(hov.sim_p[:len(hov.recorded_p)], hov.recorded_p)


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_replay_is_byte_identical_and_jobs_do_not_matter(tmp_path):
    specs = collect_trials([SMOKE])
    a = replay_batch(specs, tmp_path / "a", planner="uad", jobs=1, rerun=False)
    b = replay_batch(specs, tmp_path / "b", planner="uad", jobs=2, rerun=False)
    assert a.read_bytes() == b.read_bytes()
    for s in specs:
        for name in ("result.json", "outputs.mcap"):
            assert _digest(tmp_path / "a" / s.trial / name) == _digest(tmp_path / "b" / s.trial /
                                                                       name)
    lines = [json.loads(x) for x in a.read_text().splitlines()]
    assert [x["trial"] for x in lines] == [s.trial for s in specs]
    assert all(x["deterministic"] for x in lines)


def test_outputs_read_back_and_rrd_verifies(tmp_path):
    res = replay_to_dir(LOGS[0], tmp_path / "one", planner="uad", rerun=True)
    assert (tmp_path / "one" / "result.json").is_file()
    assert json.loads((tmp_path / "one" / "result.json").read_text()) == res
    st = ScanState()
    topics = {ch.topic for ch, _ in scan_mcap(tmp_path / "one" / "outputs.mcap", st)}
    assert {"/dodgelab/plan", "/dodgelab/sim/uav/pose", "/dodgelab/events",
            "/dodgelab/candidates"} <= topics
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "one" / "outputs.mcap"]) as ar:
        n = sum(1 for c, _t, raw in ar.messages() if ar.deserialize(raw, c.msgtype))
    assert n > 10
    rrd = tmp_path / "one" / "replay.rrd"
    from rerun.chunk import RrdReader

    paths = {str(ch.entity_path) for ch in RrdReader(str(rrd)).stream()}
    assert any(p.startswith("/world/uav/sim") for p in paths)
    assert any(p.startswith("/world/camera/image") for p in paths)
    rerun = shutil.which("rerun")
    if rerun:
        env = {"XDG_CONFIG_HOME": str(tmp_path / "cfg"), "PATH": "/usr/bin:/bin"}
        r = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True,
                           env=env, check=False)
        assert r.returncode == 0, r.stderr


def _copy_without(src: Path, dst: Path, drop: set[str], when=None) -> Path:
    """Copy ``src`` without the topics in ``drop`` (prefixes too); with ``when``, only
    the messages of those topics for which ``when(log_time_ns)`` is true are dropped."""
    st = ScanState()
    msgs = list(scan_mcap(src, st))
    with McapBagWriter(dst) as w:
        for ch, m in msgs:
            if (ch.topic in drop or any(ch.topic.startswith(d) for d in drop)) and (
                    when is None or when(m.log_time)):
                continue
            w.write_raw(ch.topic, st.schemas[ch.schema_id].name, m.data, m.log_time)
    return dst


def test_log_without_projectile_truth_is_scored_unavailable(tmp_path):
    log = _copy_without(LOGS[0], tmp_path / "noball.mcap",
                        {"/vrpn_mocap/ball/pose", "/dodgelab/gt/projectile"})
    r = run_replay(log, planner="uad").result
    assert r["scoring"]["available"] is False and r["success"] is None
    assert r["d_min_m"] is None and "projectile" in r["scoring"]["reason"]


def test_mocap_dropout_at_the_closest_approach_flags_the_score(tmp_path, results):
    """A projectile-track gap at the closest approach is measured and flagged; the
    intact log's gap is one mocap period."""
    out = results[(LOGS[0].stem, "hover")]
    intact = out.result
    assert intact["scoring"]["gap_flagged"] is False
    assert intact["scoring"]["track_gap_s"] <= 1.5 / 120
    ball = [m.log_time for ch, m in scan_mcap(LOGS[0], ScanState())
            if ch.topic == "/vrpn_mocap/ball/pose"]
    t_c = out.trace.t0_ns + intact["events"]["closest_approach"] * 1e9  # log time = stamp
    gone = [t for t in ball if abs(t - t_c) < 0.06e9]
    assert len(gone) >= 10  # 120 Hz mocap around the closest approach
    log = _copy_without(LOGS[0], tmp_path / "dropout.mcap", {"/vrpn_mocap/ball/pose"},
                        when=lambda t: abs(t - t_c) < 0.06e9)
    r = run_replay(log, planner="hover").result
    kept = sorted(set(ball) - set(gone))
    # the dropout, by a brute-force scan of the kept stamps
    gap = max(b - a for a, b in zip(kept[:-1], kept[1:], strict=True)) * 1e-9
    assert r["scoring"]["available"] is True and r["scoring"]["gap_flagged"] is True
    assert abs(r["scoring"]["track_gap_s"] - gap) < 1e-5
    assert "projectile track" in r["scoring"]["reason"]
    assert r["success"] is False  # the hovering UAV is still hit


class RaisingPlanner:
    """A plugin planner that always fails (for the batch test)."""

    name = "raising"

    def __init__(self, config=None):
        pass

    def reset(self):
        pass

    def plan(self, t, uav_state, threats, goal):
        raise RuntimeError("boom")


def test_planner_that_raises_is_recorded_and_batch_continues(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    specs = collect_trials([SMOKE])
    path = replay_batch(specs, tmp_path / "x", planner="test_replay:RaisingPlanner", rerun=False)
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert len(lines) == len(specs)
    for r in lines:  # a replay that raises is an error, never a scored failure
        assert r["success"] is None and r["d_min_m"] is None
        assert r["scoring"]["status"] == "replay_error"
        assert "RaisingPlanner" in r["error"] and "boom" in r["error"]
        validate_result(r)


def test_cli_replay_single_and_folder(tmp_path):
    run = [sys.executable, "-m", "dodgelab.cli", "replay"]
    r = subprocess.run(run + [str(LOGS[0]), "--out", str(tmp_path / "one"), "--no-rerun"],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "one" / "result.json").read_text())["planner"] == "uad"
    r = subprocess.run(run + [str(tmp_path / "missing.mcap")], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 3 and "Traceback" not in r.stderr


def test_failing_commands_leave_no_output_behind(tmp_path):
    """Bad input: one line, a documented non-zero exit, and no output folder at all."""
    dl = [sys.executable, "-m", "dodgelab.cli"]
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(bytes(range(256)) * 40)
    cases = [
        (["replay", str(LOGS[0]), "--planner", "nosuch"], 2, "unknown planner"),
        (["replay", str(LOGS[0]), "--system", "nosys"], 2, "--system"),
        (["replay", str(LOGS[0]), "--system", "lu2022", "--planner", "uad"], 2,
         "takes release candidates"),
        (["replay", str(SMOKE), "--planner", "lu2022"], 2, "takes ball tracks"),
        (["report", "ablation", str(SMOKE), "--planners", "uad,lu2022"], 2,
         "takes ball tracks"),
        (["replay", str(junk)], 4, "not a recording"),
        (["replay", str(LOGS[0]), "--topic", "uav=/no/such"], 6, "no such topic"),
        (["replay", str(SMOKE), "--planner", "nosuch"], 2, "unknown planner"),
        (["report", "ablation", str(SMOKE), "--planners", "uad,nosuch"], 2, "unknown planner"),
        (["sweep", str(SMOKE), "--param", "threat.beta=1", "--planners", "nosuch"], 2,
         "unknown planner"),
    ]
    for i, (args, code, words) in enumerate(cases):
        out = tmp_path / f"out{i}"
        r = subprocess.run(dl + args + ["--out", str(out)], capture_output=True, text=True,
                           check=False)
        assert r.returncode == code, (args, r.stderr)
        assert words in r.stderr and "Traceback" not in r.stderr
        assert len(message_lines(r.stderr)) == 1, r.stderr
        assert not out.exists(), args


def test_cli_replay_warns_of_a_damaged_log_and_rrd_only_when_written(tmp_path):
    data = LOGS[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.9)])
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "replay", str(cut), "--out",
                        str(tmp_path / "o"), "--no-rerun"], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 0, r.stderr
    assert "warning:" in r.stderr and "damaged recording" in r.stderr
    assert "truncated at byte" in " ".join(r.stderr.split())
    assert "replay.rrd" not in r.stdout and not (tmp_path / "o" / "replay.rrd").exists()


def test_replans_are_sequential_and_plans_activate_in_order(results):
    for log in LOGS:
        plans = results[(log.stem, "uad")].trace.plans
        done = -np.inf
        for p in plans:
            assert p.t_s >= done - 1e-12  # a replan starts after the previous solve ended
            done = p.t_s + p.solve_ms * 1e-3
        act = [p.t_active_s for p in plans if p.accepted]
        assert act == sorted(act)


def test_baseline_system_lines_up_and_never_sees_the_ball_before_release():
    for log in LOGS:
        ours = run_replay(log, system="papt-uad").result
        base = run_replay(log, system="lu2022").result
        assert base["system"] == "lu2022" and base["planner"] == "lu2022"
        assert "colour-and-shape detector" in base["label"]
        assert (ours["trial"], ours["log_id"]) == (base["trial"], base["log_id"])
        assert base["events"]["release"] == ours["events"]["release"]
        det = base["events"]["projectile_first_detected"]
        assert det is None or det > base["events"]["release"]
        assert base["scoring"]["available"] and base["d_min_m"] is not None


def test_baseline_without_colour_stream_is_scored_not_crashed(tmp_path):
    log = _copy_without(LOGS[0], tmp_path / "nocolour.mcap",
                        {"/camera/camera/color/image_raw"})
    r = run_replay(log, system="lu2022").result
    assert r["error"] is None and r["perception"]["detected"] is False
    assert r["perception"]["skip_reasons"].get("no_rgb", 0) > 0
    assert r["success"] is False and r["d_min_m"] < 0.4  # no detection, no dodge: hit


def test_validate_result_refuses_what_the_schema_refuses():
    """The cached validator says what ``jsonschema.validate`` says (an independent call)."""
    import jsonschema

    from dodgelab.sim.batch import RESULT_SCHEMA, failure_result

    schema = json.loads(RESULT_SCHEMA.read_text(encoding="utf-8"))
    good = failure_result("t", "t.mcap", "papt-uad", "uad", "0123456789abcdef", {}, "boom")
    validate_result(good)
    jsonschema.validate(good, schema)
    for bad in ({k: v for k, v in good.items() if k != "trial"}, {**good, "seed": "zero"}):
        with pytest.raises(jsonschema.ValidationError) as ref:
            jsonschema.validate(bad, schema)
        with pytest.raises(ValueError, match="does not match its schema") as got:
            validate_result(bad)
        assert str(got.value).endswith(ref.value.message)
