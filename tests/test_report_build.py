"""build_report from fake results: files, independent recomputation, determinism, labels."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from reportfake import fake_results

from dodgelab.report import tables as T  # noqa: N812
from dodgelab.report.ablation import build_report, load_results, read_jsonl

PLANNERS = ["uad", "uad-notemporal", "uad-nospatial"]
Z = 1.959963984540054


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score interval written out from the textbook formula (independent of stats.py)."""
    p = k / n
    c = (p + Z**2 / (2 * n)) / (1 + Z**2 / n)
    h = Z / (1 + Z**2 / n) * math.sqrt(p * (1 - p) / n + Z**2 / (4 * n**2))
    return c - h, c + h


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rep")
    build_report(fake_results(), out, "dodgelab report ablation x --planners uad", PLANNERS,
                 None)
    return out


def test_writes_every_file(report):
    for f in ("report.md", "report.html", "trials.csv", "trials.parquet", "summary.csv",
              "figures/success_rate.png", "figures/d_min.png", "figures/timeline.png"):
        assert (report / f).is_file() and (report / f).stat().st_size > 0, f


def test_summary_recomputed_from_trials_csv(report):
    trials = pd.read_csv(report / "trials.csv")
    summary = pd.read_csv(report / "summary.csv")
    assert {"planner", "trials", "success_rate", "mean_d_min_m", "success_ci_low",
            "success_ci_high", "d_min_ci_low", "d_min_ci_high"} <= set(summary.columns)
    assert set(trials["success"].dropna().unique()) <= {0, 1}
    scored = trials[trials["success"].notna()]
    g = scored.groupby("arm")
    mine = pd.DataFrame({"trials": g.size(), "successes": g["success"].sum(),
                         "rate": g["success"].mean(), "d": g["d_min_m"].mean()})
    unscored = trials[trials["success"].isna()].groupby("arm").size()
    assert len(summary) == len(mine) == 4
    for _, s in summary.iterrows():
        m = mine.loc[s["arm"]]
        assert s["trials"] == m["trials"]
        assert s["success_rate"] == pytest.approx(m["rate"], abs=1e-12)
        assert s["mean_d_min_m"] == pytest.approx(m["d"], abs=1e-12)
        lo, hi = wilson(int(m["successes"]), int(m["trials"]))
        assert s["success_ci_low"] == pytest.approx(lo, abs=1e-12)
        assert s["success_ci_high"] == pytest.approx(hi, abs=1e-12)
        assert s["d_min_ci_low"] < s["mean_d_min_m"] < s["d_min_ci_high"]
        assert s["unscored"] == unscored.get(s["arm"], 0)
    # the fake results mark the first 2 trials of each PAPT planner as unscored
    assert summary.set_index("arm").loc["uad", "unscored"] == 2
    assert summary.set_index("arm").loc["lu2022", "unscored"] == 0
    # arms in the order asked for, the baseline after
    assert list(summary["arm"]) == ["uad", "uad-notemporal", "uad-nospatial", "lu2022"]


def test_parquet_matches_csv(report):
    a = pd.read_parquet(report / "trials.parquet")
    b = pd.read_csv(report / "trials.csv")
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b) == 4 * 36
    assert (a["trial"] == b["trial"]).all()
    np.testing.assert_allclose(a["d_min_m"].astype(float), b["d_min_m"].astype(float))
    assert a["success"].dtype == "Int64"


def test_grid_and_robustness_recomputed(report):
    trials = pd.read_csv(report / "trials.csv")
    uad = trials[(trials["arm"] == "uad") & trials["success"].notna()]
    overall = uad.groupby(["factors.distance_m", "factors.speed_band"])["success"].mean()
    md = (report / "report.md").read_text()
    grid = md.split("(Table IV layout)**")[1].split("*success rate")[0]
    line = next(x for x in grid.splitlines() if x.startswith("| Overall"))
    cells = [c.strip().split(" ")[0] for c in line.strip("|").split("|")[1:]]
    want = [f"{100 * overall[(d, b)]:.1f}" for d in (3.0, 4.0) for b in ("low", "high")]
    assert cells == want
    # robustness: SD/CV of per-level rates across joint configurations
    jc = uad["factors.hand"].str[0].str.upper() + uad["factors.windup"].map(
        {"visible": "V", "hidden": "H"})
    rates = uad.groupby(jc)["success"].mean()
    sd = rates.std(ddof=1)
    block = md.split("Robustness: Joint configuration (hand / wind-up)**")[1]
    sd_line = next(x for x in block.splitlines() if x.startswith("| SD"))
    cv_line = next(x for x in block.splitlines() if x.startswith("| CV"))
    assert sd_line.split("|")[2].strip() == f"{100 * sd:.2f}"
    assert cv_line.split("|")[2].strip() == f"{100 * sd / rates.mean():.2f}"


def test_report_states_command_versions_hash_unscored_and_baseline_label(report):
    md = (report / "report.md").read_text()
    head = md[:900]
    assert "dodgelab report ablation x --planners uad" in head
    assert "numpy " + np.__version__ in head and "python " in head and "dodgelab " in head
    assert "`0123456789abcdef`" in head
    assert "6 unscored" in md and "excluded from every rate" in md
    html = (report / "report.html").read_text()
    assert md.count(T.LU2022_NOTE) >= 2 and T.LU2022_NOTE in html
    assert html.count('src="data:image/png;base64,') == 3
    assert "<table>" in html and 'src="figures/' not in html


def test_report_counts_scores_that_bridge_a_mocap_gap(tmp_path):
    res = fake_results()
    flagged = [r for r in res if r["scoring"]["available"]][:3]
    for r in res:
        r["scoring"]["gap_flagged"] = r in flagged
        r["scoring"]["track_gap_s"] = 0.2 if r in flagged else 1 / 120
    build_report(res, tmp_path, "x", PLANNERS, None)
    md = (tmp_path / "report.md").read_text()
    assert "3 scored result(s) bridge a track gap" in md
    rows = pd.read_csv(tmp_path / "trials.csv")
    assert int(rows["scoring.gap_flagged"].sum()) == 3
    plain = tmp_path / "plain"
    build_report(fake_results(), plain, "x", PLANNERS, None)
    assert "bridge a track gap" not in (plain / "report.md").read_text()


def test_deterministic_bytes(report, tmp_path):
    build_report(fake_results(), tmp_path, "dodgelab report ablation x --planners uad",
                 PLANNERS, None)
    for f in ("trials.csv", "summary.csv", "report.md", "report.html", "trials.parquet",
              "figures/success_rate.png", "figures/d_min.png", "figures/timeline.png"):
        assert (tmp_path / f).read_bytes() == (report / f).read_bytes(), f


def test_input_order_does_not_matter(report, tmp_path):
    res = fake_results()[::-1]
    build_report(res, tmp_path, "dodgelab report ablation x --planners uad", PLANNERS, None)
    for f in ("trials.csv", "summary.csv", "report.md"):
        assert (tmp_path / f).read_bytes() == (report / f).read_bytes(), f


def test_filters_planners_and_defaults_the_system(tmp_path):
    res = fake_results(with_system=False)  # engine without a 'system' key
    build_report(res, tmp_path, "cmd", ["uad", "uad-nospatial"], None)
    s = pd.read_csv(tmp_path / "summary.csv")
    assert list(s["arm"]) == ["uad", "uad-nospatial", "lu2022"]
    assert (s.set_index("arm").loc["uad", "system"]) == "papt-uad"
    md = (tmp_path / "report.md").read_text()
    assert "uad-notemporal" not in md.split("## Dodging strategies")[1].split("## System")[0]
    build_report(res, tmp_path / "b", "cmd", ["uad"], ["papt-uad"])
    s = pd.read_csv(tmp_path / "b" / "summary.csv")
    assert list(s["arm"]) == ["uad"]
    assert "Only one system" in (tmp_path / "b" / "report.md").read_text()


def test_lead_time_is_release_minus_first_detection():
    r = {"events": {"release": 7.42, "risk_detected": 7.28, "projectile_first_detected": None}}
    assert T.lead_time(r) == (pytest.approx(0.14), "risk_detected")
    r = {"events": {"release": 7.42, "risk_detected": 7.53, "projectile_first_detected": 7.51}}
    assert T.lead_time(r) == (pytest.approx(-0.09), "projectile_first_detected")
    assert T.lead_time({"events": {"release": None, "risk_detected": 1.0}}) == (None, None)


def test_sweep_results_make_one_arm_per_parameter_point(tmp_path):
    res = []
    for alpha in (0.5, 1.0):
        for r in fake_results(seed=int(alpha * 10))[:36]:  # the uad arm
            r = dict(r, params={"threat.alpha": alpha}, key=f"{r['trial']}-{alpha}")
            res.append(r)
    p = tmp_path / "results.jsonl"
    p.write_text("".join(json.dumps(r) + "\n" for r in res) + '{"trial": "torn', "utf-8")
    loaded, runs = load_results([p])
    assert len(loaded) == 72 and runs == {}
    build_report(loaded, tmp_path / "rep", "cmd", ["uad"], None)
    s = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert list(s["arm"]) == ["uad [threat.alpha=0.5]", "uad [threat.alpha=1.0]"]
    assert list(s["params"]) == ["threat.alpha=0.5", "threat.alpha=1.0"]
    t = pd.read_csv(tmp_path / "rep" / "trials.csv")
    assert set(t["params.threat.alpha"]) == {0.5, 1.0}


def test_read_jsonl_rejects_a_corrupt_middle_line(tmp_path):
    from dodgelab.errors import ConfigError

    p = tmp_path / "r.jsonl"
    p.write_text('{"trial": "a", "planner": "uad"}\nnot json\n{"trial": "b"}\n')
    with pytest.raises(ConfigError, match=":2:"):
        read_jsonl(p)


def test_no_results_is_a_usage_error(tmp_path):
    from dodgelab.errors import UsageError

    with pytest.raises(UsageError):
        build_report(fake_results(), tmp_path, "cmd", ["nonexistent"], ["papt-uad"])


def test_paths_figure_from_the_run_trace(tmp_path):
    from test_export_outputs import make_trace

    from dodgelab.export.view import write_trace_npz

    res = [r for r in fake_results() if r["trial"] == "grid-0005"
           and r["planner"] in ("uad", "lu2022")]
    for r in res:
        run = tmp_path / "runs" / r["planner"] / r["trial"]
        run.mkdir(parents=True)
        write_trace_npz(make_trace(seed=len(r["planner"])), run / "trace.npz")
    runs = {(T.arm_of(r).label, r["trial"]): tmp_path / "runs" / r["planner"] / r["trial"]
            for r in res}
    build_report(res, tmp_path / "rep", "cmd", ["uad"], None, runs=runs)
    png = tmp_path / "rep" / "figures" / "paths.png"
    assert png.is_file() and png.stat().st_size > 5000
    assert "paths.png" in (tmp_path / "rep" / "report.md").read_text()
