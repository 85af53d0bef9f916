"""The report/sweep Typer commands, wired into a scratch app exactly as the lead will."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import typer
from reportfake import fake_results
from typer.testing import CliRunner

from dodgelab.errors import DodgelabError, UsageError
from dodgelab.runner_cli import register


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    a = typer.Typer(no_args_is_help=True)

    @a.command()
    def info() -> None:
        """(a placeholder so the scratch app is a group, like the real one)"""

    register(a)
    return a


def test_help_texts_and_examples(app):
    import typer.main

    group = typer.main.get_command(app)
    report = group.commands["report"]
    for cmd in (report.commands["ablation"], group.commands["sweep"]):
        assert cmd.help and cmd.epilog.startswith("Example: dodgelab ")
        for p in cmd.params:
            if p.name != "help":
                assert (getattr(p, "help", "") or "").strip(), f"{cmd.name} {p.name}"
    r = CliRunner().invoke(app, ["report", "ablation", "--help"], terminal_width=200)
    assert r.exit_code == 0 and "--from-results" in r.output and "--systems" in r.output
    r = CliRunner().invoke(app, ["sweep", "--help"], terminal_width=200)
    assert r.exit_code == 0 and "--scheduler" in r.output and "uad.alpha" in r.output


def test_report_from_results(app, tmp_path):
    rj = tmp_path / "results.jsonl"
    rj.write_text("".join(json.dumps(r) + "\n" for r in fake_results()))
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "ablation", "--from-results", str(rj),
                                 "--planners", "uad,uad-nospatial", "--out", str(out)])
    assert r.exit_code == 0, r.output + repr(r.exception)
    s = pd.read_csv(out / "summary.csv")
    assert list(s["arm"]) == ["uad", "uad-nospatial", "lu2022"]


@pytest.mark.parametrize("args", [
    ["report", "ablation", "--out", "x"],  # no inputs, no results
    ["report", "ablation", "--from-results", "nope.jsonl"],
    ["report", "ablation", "--from-results", "x.jsonl", "--planners", "uad,uad"],
    ["sweep", "nope.mcap", "--param", "uad.alpha=1"],
    ["sweep", "nope.mcap", "--param", "uad.nokey=1"],
])
def test_user_errors_are_dodgelab_errors(app, tmp_path, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.jsonl").write_text("")
    r = CliRunner().invoke(app, args)
    assert r.exit_code != 0
    assert isinstance(r.exception, DodgelabError), repr(r.exception)
    assert "\n" not in str(r.exception)


def test_sweep_scheduler_without_dask_is_a_usage_error(app, tmp_path):
    log = tmp_path / "a.mcap"
    log.write_bytes(b"")
    r = CliRunner().invoke(app, ["sweep", str(log), "--scheduler", "tcp://h:1",
                                 "--out", str(tmp_path / "o")])
    assert isinstance(r.exception, UsageError)
