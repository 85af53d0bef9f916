"""The code base stays ruff clean and every CLI command documents an example."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from dodgelab.cli import app


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_clean(repo):
    r = subprocess.run(["ruff", "check", "dodgelab", "tests"], cwd=repo, capture_output=True,
                       text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_command_has_help_with_example():
    import typer.main

    group = typer.main.get_command(app)
    for name, cmd in group.commands.items():
        sub = getattr(cmd, "commands", None)  # a group: itself and its commands
        cmds = [(name, cmd), *sub.items()] if sub else [(name, cmd)]
        for n, c in cmds:
            assert c.help, f"{n} has no help"
            assert c.epilog and "Example: dodgelab" in c.epilog, f"{n} has no example"
            for p in c.params:
                if p.name != "help" and getattr(p, "help", None) is not None:
                    assert p.help.strip(), f"{n} --{p.name} has empty help"


def test_help_runs_without_traceback():
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "--help"], capture_output=True,
                       text=True, check=False)
    assert r.returncode == 0 and "info" in r.stdout
