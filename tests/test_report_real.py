"""run_ablation on the committed smoke logs: replays, reuse, identical tables on a rerun."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from dodgelab.errors import UsageError
from dodgelab.runner import run_ablation

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke"
pytestmark = pytest.mark.skipif(not sorted(SMOKE.glob("*.mcap")),
                                reason="sample_logs/smoke/*.mcap not present")


def suite(tmp_path: Path) -> Path:
    """A suite.json over the smoke logs with their factors (absolute file paths)."""
    src = json.loads((SMOKE / "suite.json").read_text())
    trials = []
    for t in src["trials"]:
        if not (SMOKE / t["file"]).is_file():
            continue
        f = {k: v for k, v in t.items() if k not in ("file", "trial_id", "trial", "id")}
        trials.append({"trial": t.get("trial") or t["trial_id"],
                       "file": str(SMOKE / t["file"]), **f})
    p = tmp_path / "suite.json"
    p.write_text(json.dumps({"suite": "smoke", "trials": trials}))
    return p


@pytest.fixture(scope="module")
def ablation(tmp_path_factory) -> tuple[Path, Path, list]:
    """One ablation over the smoke suite with two planners (replays 2 × n trials)."""
    tmp = tmp_path_factory.mktemp("abl")
    s = suite(tmp)
    seen: list = []
    run_ablation([s], ["uad", "uad-notemporal"], None, tmp / "rep", jobs=2,
                 command="dodgelab report ablation suite.json",
                 progress=lambda d, t: seen.append((d, t)))
    return s, tmp / "rep", seen


def test_run_ablation_writes_runs_and_report(ablation):
    s, out, seen = ablation
    trials_in = json.loads(s.read_text())["trials"]
    n = len(trials_in)
    assert seen[0] == (0, 2 * n) and seen[-1] == (2 * n, 2 * n)
    for planner in ("uad", "uad-notemporal"):
        for t in trials_in:
            r = json.loads((out / "runs" / planner / t["trial"] / "result.json").read_text())
            assert r["planner"] == planner and r["factors"]["distance_m"] == t["distance_m"]
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary["arm"]) == ["uad", "uad-notemporal"]
    assert (summary["trials"] + summary["unscored"] == n).all()
    trials = pd.read_csv(out / "trials.csv")
    assert "factors.distance_m" in trials and trials["error"].isna().all()
    assert (out / "figures" / "paths.png").is_file(), (out / "report.md").read_text()


def test_rerun_reuses_results_and_reproduces_tables(ablation, monkeypatch):
    s, out, _ = ablation
    before = {f: (out / f).read_bytes() for f in ("trials.csv", "summary.csv", "report.md")}
    import dodgelab.sim.batch as batch

    def boom(*a, **k):
        raise AssertionError("replayed although a matching result.json exists")

    monkeypatch.setattr(batch, "replay_to_dir", boom)
    run_ablation([s], ["uad", "uad-notemporal"], None, out, jobs=1,
                 command="dodgelab report ablation suite.json")
    for f, b in before.items():
        assert (out / f).read_bytes() == b, f


def test_from_results_only_replays_what_is_missing(ablation, tmp_path):
    s, out, _ = ablation
    lines = [json.loads(p.read_text())
             for p in sorted((out / "runs" / "uad").rglob("result.json"))]
    rj = tmp_path / "results.jsonl"
    rj.write_text("".join(json.dumps(r) + "\n" for r in lines))
    # every uad result is in the file: nothing to replay, no runs/ folder
    run_ablation([s], ["uad"], None, tmp_path / "b", from_results=[rj], command="x")
    assert not (tmp_path / "b" / "runs").exists()
    got = pd.read_csv(tmp_path / "b" / "summary.csv")
    want = pd.read_csv(out / "summary.csv").iloc[:1]
    pd.testing.assert_frame_equal(got, want)


def test_baseline_system_is_replayed_and_labelled(tmp_path):
    import inspect

    from dodgelab.report.tables import LU2022_NOTE
    from dodgelab.sim.batch import replay_to_dir

    s = suite(tmp_path)
    one = json.loads(s.read_text())
    one["trials"] = one["trials"][:1]
    s.write_text(json.dumps(one))
    if "system" not in inspect.signature(replay_to_dir).parameters:
        with pytest.raises(UsageError, match="lu2022"):
            run_ablation([s], ["uad"], ["papt-uad", "lu2022"], tmp_path / "x")
        return
    md = run_ablation([s], ["uad"], ["papt-uad", "lu2022"], tmp_path / "x", command="x")
    summary = pd.read_csv(tmp_path / "x" / "summary.csv")
    assert list(summary["arm"]) == ["uad", "lu2022"]
    assert list(summary["system"]) == ["papt-uad", "lu2022"]
    text = md.read_text()
    assert "System comparison (PAPT + UAD vs Lu et al. 2022)" in text
    assert text.count(LU2022_NOTE) >= 2
    trials = pd.read_csv(tmp_path / "x" / "trials.csv")
    assert len(trials) == 2 and set(trials["system"]) == {"papt-uad", "lu2022"}
