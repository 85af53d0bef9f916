"""Scorability on logs built from the sample logs: a cut recording, a log with no throw and
a log whose projectile mocap stops 0.2 s after release are unscored with the right status
and excluded from every rate; a report over a folder with a trial that raises exits 9."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from test_replay import _copy_without

from dodgelab.config import Config
from dodgelab.log import open_recording
from dodgelab.metrics.result import build_result
from dodgelab.report.ablation import build_report
from dodgelab.sim.batch import validate_result
from dodgelab.sim.replay import run_replay

ROOT = Path(__file__).resolve().parents[1]
SMOKE0 = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"
TRACKING = ROOT / "sample_logs" / "tracking.mcap"
DL = [sys.executable, "-m", "dodgelab.cli"]

pytestmark = pytest.mark.skipif(not (SMOKE0.is_file() and TRACKING.is_file()),
                                reason="sample logs missing")


def _result(log: Path, planner: str = "uad") -> dict:
    r = build_result(run_replay(log, planner=planner), Config())
    validate_result(r)
    return r


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("scorability")
    cut = tmp / "cut.mcap"
    cut.write_bytes(SMOKE0.read_bytes()[:2_500_000])  # the 2.5 MB cut
    rec = open_recording(SMOKE0)
    rel_ns = min(r["t_ns"] for r in rec.read(images=False).gt.releases)
    lost = _copy_without(SMOKE0, tmp / "lost.mcap", {"/vrpn_mocap/ball/pose"},
                         when=lambda t: t > rel_ns + 0.2e9)  # mocap log time = stamp
    return {"cut": cut, "lost": lost, "intact": SMOKE0}


@pytest.fixture(scope="module")
def results(logs) -> dict[str, dict]:
    return {k: _result(p) for k, p in logs.items()}


def test_cut_log_is_unscored_not_a_success(results):
    r = results["cut"]
    assert r["recording"]["damage"]  # recovered from a truncated file
    assert r["scoring"]["status"] == "ends_before_closest_approach"
    assert r["success"] is None and r["d_min_m"] is None and r["scoring"]["available"] is False
    assert r["events"]["closest_approach"] is None
    assert r["scoring"]["release_s"] is not None  # the throw happened; its end is not seen


def test_projectile_lost_soon_after_release_is_unscored(results):
    r = results["lost"]
    assert r["scoring"]["status"] == "projectile_lost_before_closest_approach"
    assert r["success"] is None and r["d_min_m"] is None
    assert results["intact"]["scoring"]["status"] == "scored"
    assert results["intact"]["success"] is True


def test_no_throw_log_is_unscored_and_its_triggers_are_false_alarms(tmp_path):
    """Every trigger on a log without a throw is a false alarm. With the default R_s the
    calibrated tracking log raises none; a trigger-happy setting (release acceleration
    threshold theta_a = 3 m/s^2, safety radius 1.5 m, tube growth beta = 2 m/s) makes the
    risk test fire on the free wrist motion, and replay prints it."""
    happy = ["--set", "perception.theta_a=3", "--set", "threat.safety_radius_m=1.5",
             "--set", "threat.beta=2"]
    for sets, expect in (([], None), (happy, True)):
        out = tmp_path / f"trk{len(sets)}"
        r = subprocess.run(DL + ["replay", str(TRACKING), "--planner", "uad", "--no-rerun",
                                 "--out", str(out), *sets], capture_output=True, text=True,
                           check=False)
        assert r.returncode == 0, r.stderr
        res = json.loads((out / "result.json").read_text())
        assert res["scoring"]["status"] == "no_release" and res["success"] is None
        fa = [x for x in res["triggers"] if x["released_within_s"] is None]
        assert len(fa) == len(res["triggers"]) == res["scoring"]["false_alarms"]
        if fa:
            assert "false alarm" in r.stdout and f"{fa[0]['t']:.2f} s" in r.stdout
        else:
            assert "false alarm" not in r.stdout
        if expect:
            assert fa, "the trigger-happy setting should make the idle wrist raise an alarm"


def test_unscored_trials_are_excluded_from_every_rate(results, tmp_path):
    quiet = _result(TRACKING)
    res = [dict(results[k], trial=k) for k in ("cut", "lost", "intact")] + [quiet]
    build_report(res, tmp_path, "cmd", ["uad"], None)
    s = pd.read_csv(tmp_path / "summary.csv").set_index("arm").loc["uad"]
    assert (s["trials"], s["successes"], s["unscored"], s["errors"]) == (1, 1, 3, 0)
    assert s["success_rate"] == 1.0
    minutes = quiet["recording"]["duration_s"] / 60
    assert s["no_throw_trials"] == 1
    assert s["false_alarms_per_min"] == pytest.approx(quiet["scoring"]["false_alarms"] / minutes)
    rows = pd.read_csv(tmp_path / "trials.csv").set_index("trial")
    assert rows["success"].isna().sum() == 3 and rows.loc["intact", "success"] == 1
    md = (tmp_path / "report.md").read_text()
    assert "1 no_release" in md and "1 projectile_lost_before_closest_approach" in md


def test_report_ablation_with_a_trial_that_raises_exits_9(tmp_path):
    folder = tmp_path / "logs"
    folder.mkdir()
    shutil.copy(SMOKE0, folder / "a.mcap")
    (folder / "b.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)  # not readable
    out = tmp_path / "rep"
    r = subprocess.run(DL + ["report", "ablation", str(folder), "--planners", "hover",
                             "--out", str(out)], capture_output=True, text=True, check=False)
    assert r.returncode == 9, r.stderr
    assert "errors" in r.stderr and "Traceback" not in r.stderr
    s = pd.read_csv(out / "summary.csv").set_index("arm").loc["hover"]
    assert (s["trials"], s["errors"], s["unscored"], s["total"]) == (1, 1, 0, 2)
    assert s["success_rate"] == 0.0  # over the trial that replayed: hover is hit
    md = (out / "report.md").read_text()
    assert "Replay errors" in md and "| b |" in md
    # a replay batch over the same folder: exit 9, the error line, the rate over the rest
    r = subprocess.run(DL + ["replay", str(folder), "--planner", "hover", "--no-rerun",
                             "--out", str(tmp_path / "batch")], capture_output=True,
                       text=True, check=False)
    assert r.returncode == 9, r.stderr
    lines = [json.loads(x) for x in (tmp_path / "batch" / "results.jsonl").read_text()
             .splitlines()]
    assert [x["scoring"]["status"] for x in lines] == ["scored", "replay_error"]
    assert lines[1]["success"] is None and lines[1]["error"]
    assert "success 0/1 scored" in r.stdout and "1 error(s) excluded" in r.stdout


def test_table2_baseline_distance_counts_only_true_detections(tmp_path):
    """Without the projectile's track every baseline detection is unverified: no effective
    distance, all of them false positives; with it, true detections give the distance."""
    noball = _copy_without(SMOKE0, tmp_path / "noball.mcap",
                           {"/vrpn_mocap/ball/pose", "/dodgelab/gt/projectile"})
    got = {}
    for name, log in (("intact", SMOKE0), ("noball", noball)):
        j = tmp_path / f"{name}.json"
        r = subprocess.run(DL + ["metrics", str(log), "--json", str(j)], capture_output=True,
                           text=True, check=False)
        assert r.returncode == 0, r.stderr
        got[name] = json.loads(j.read_text())["table2"]["lu2022"]
    ok, bad = got["intact"], got["noball"]
    assert ok["true_detection_frames"] > 0 and ok["effective_distance_m"] is not None
    assert bad["detections_3d"] == ok["detections_3d"] > 0  # the same perception
    assert bad["effective_distance_m"] is None
    assert bad["false_positive_detections"] == bad["detections_3d"]


def test_motion_onset_is_when_the_wrist_starts_moving():
    """The synthetic wind-up start (from the scenario metadata) against the wrist mocap:
    idle sway is ~0.1 m/s; the wind-up starts at rest (minimum jerk), so it passes 0.4 m/s
    a little after the onset (~0.1 of a 0.3-0.8 s wind-up), never before."""
    import numpy as np

    from dodgelab.sim.replay import _truth

    for log in sorted(SMOKE0.parent.glob("*.mcap")):
        rec = open_recording(log)
        data = rec.read(images=False)
        truth = _truth(data, rec.t0_ns, rec.scenario)
        w = data.tracks["wrist"]
        t = (w.t_ns - rec.t0_ns) * 1e-9
        sp = np.linalg.norm(np.diff(w.p, axis=0), axis=1) / np.diff(t)
        rel = truth["releases_s"][0]
        # the last time before the release the wrist was idle, then fast for good
        idle = np.nonzero((sp < 0.4) & (t[1:] < rel - 0.3))[0]
        moving = t[1:][idle[-1] + 1]
        assert truth["onset_s"] <= moving <= truth["onset_s"] + 0.12, (log.name, moving)
