"""Progress without a terminal: one plain line per finished trial, never a rich bar."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_replay_prints_one_plain_line_per_trial(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT), CI="true", RERUN_ANALYTICS="0")
    with open(tmp_path / "stderr.txt", "w") as fe:
        r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "replay",
                            str(ROOT / "sample_logs" / "smoke"), "--out", str(tmp_path / "x"),
                            "--no-rerun"], stdout=subprocess.PIPE, stderr=fe, text=True,
                           env=env, cwd=tmp_path, check=False, timeout=600)
    assert r.returncode == 0
    err = (tmp_path / "stderr.txt").read_text()
    assert "\x1b[" not in err  # no escape codes, no bar
    done = [ln for ln in err.splitlines() if " done (" in ln]
    assert [re.sub(r" \(.*\)$", "", ln) for ln in done] == [
        f"replay: {k}/3 smoke-000{k - 1} done" for k in (1, 2, 3)]



def test_report_ablation_prints_plain_lines_and_does_not_wrap(tmp_path: Path) -> None:
    """Without a terminal, report ablation prints a line per finished replay, no bar, and
    its closing line unwrapped however long the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), CI="true", RERUN_ANALYTICS="0")
    out = tmp_path / ("a-long-report-folder-name-" * 4)
    logs = [str(ROOT / "sample_logs" / "smoke" / f"smoke-000{k}.mcap") for k in (1, 2)]
    with open(tmp_path / "stderr.txt", "w") as fe:
        r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "report", "ablation", *logs,
                            "--planners", "hover", "--out", str(out)], stdout=subprocess.PIPE,
                           stderr=fe, text=True, env=env, cwd=tmp_path, check=False,
                           timeout=600)
    assert r.returncode == 0
    err = (tmp_path / "stderr.txt").read_text()
    assert "\x1b[" not in err
    done = [re.sub(r" \(.*\)$", "", ln) for ln in err.splitlines() if " done (" in ln]
    assert done == ["replay: 1/2 done", "replay: 2/2 done"]
    (wrote,) = [ln for ln in r.stdout.splitlines() if ln.startswith("wrote ")]
    assert wrote.endswith(f"in {out}")

def test_plain_heartbeat_during_a_long_step(monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from dodgelab import cli

    monkeypatch.setattr(cli, "PLAIN_EVERY_S", 0.05)
    monkeypatch.setenv("CI", "true")
    with cli.Progress("metrics long.mcap", 1) as p:
        time.sleep(0.3)
        p.update(1, 1, "long.mcap")
    lines = capsys.readouterr().err.splitlines()
    assert sum(ln.startswith("metrics long.mcap: running (") for ln in lines) >= 2
    assert lines[-1].startswith("metrics long.mcap: 1/1 long.mcap done (")


def test_heartbeat_filter_matches_the_cli_format_and_keeps_errors(capsys) -> None:
    """tests' message_lines drops exactly the heartbeat lines the CLI prints."""
    from cliout import message_lines

    from dodgelab.cli import Progress

    p = Progress("replay smoke-0000")
    p._line(f"{p.what}: running ({p._elapsed()})")
    beat = capsys.readouterr().err
    text = beat + "error: /x/y.mcap: no depth topic (running (5.0 s) is not a beat)\n"
    assert message_lines(text) == [text.splitlines()[1]]
    assert message_lines(beat) == []
