"""Every command's ``--help`` as a user sees it: each command and group has an example, and
no help text loses a placeholder to the markup renderer (typer renders help as Markdown:
``<trial>`` is an HTML tag there and disappears)."""

from __future__ import annotations

import re

import pytest
import typer
import typer.main
from typer.testing import CliRunner

from dodgelab.cli import app


def _walk(cmd, path: list[str]):
    """``(path, click command)`` of ``cmd`` and every sub-command under it, groups too."""
    yield path, cmd
    for name, sub in (getattr(cmd, "commands", None) or {}).items():
        yield from _walk(sub, [*path, name])


def _squash(text: str) -> str:
    """``text`` with the help panels' box characters gone and whitespace runs as one space."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def _render(a: typer.Typer, path: list[str]) -> str:
    r = CliRunner().invoke(a, [*path, "--help"], env={"COLUMNS": "3000"})
    assert r.exit_code == 0, (path, r.output)
    return r.output


def lost_texts(a: typer.Typer) -> list[str]:
    """The help texts (a command's help or epilog, a parameter's help) of ``a`` that its
    rendered ``--help`` does not show verbatim (Markdown code spans lose their backticks:
    that is the only change allowed)."""
    lost = []
    for path, cmd in _walk(typer.main.get_command(a), []):
        shown = _squash(_render(a, path))
        texts = [cmd.help or "", cmd.epilog or ""]
        texts += [getattr(p, "help", None) or "" for p in cmd.params]
        for t in texts:
            want = _squash(t.replace("`", ""))
            if want and want not in shown:
                lost.append(f"{' '.join(['dodgelab', *path])}: {want}")
    return lost


def test_no_help_text_loses_a_placeholder() -> None:
    assert lost_texts(app) == []
    shown = _squash(_render(app, ["view"]))
    assert "default: TRIAL-side-by-side.rrd here" in shown


def test_the_check_finds_a_placeholder_the_renderer_eats() -> None:
    """The check above can fail: ``<trial>`` in a Markdown-rendered help is caught."""
    scratch = typer.Typer(rich_markup_mode="markdown")

    @scratch.command()
    def one(out: str = typer.Option("x", help="Write <trial>-x.rrd here.")) -> None:
        """A command."""

    @scratch.command()
    def two() -> None:
        """Another (a group needs two)."""

    assert lost_texts(scratch) == ["dodgelab one: Write <trial>-x.rrd here."]


def test_every_command_and_group_shows_an_example() -> None:
    """The root, each group (``export``, ``report``) and each command: an epilog with a
    ``dodgelab ...`` line, shown by ``--help``."""
    seen = []
    for path, cmd in _walk(typer.main.get_command(app), []):
        assert cmd.epilog and "Example: dodgelab " in cmd.epilog, path
        assert "Example: dodgelab " in _squash(_render(app, path)), path
        seen.append(" ".join(path))
    assert {"export", "report", "export tum", "report ablation", "sweep"} <= set(seen)


@pytest.mark.parametrize("path", [["metrics"], ["sweep"], ["report"], ["export"]])
def test_examples_use_current_flags_and_need_no_extra(path: list[str]) -> None:
    """No example spells the deprecated ``--json FILE``; the first example of each runs
    on a plain install (a Dask one is labelled as needing the extra)."""
    shown = _squash(_render(app, path))
    assert not re.search(r"--json \S+\.json", shown), shown
    first = shown.split("Example: ", 1)[1].split(" On Dask", 1)[0]
    assert "--executor dask" not in first
    if path == ["metrics"]:
        assert "--json-out metrics.json" in shown
    if path == ["sweep"]:
        assert "needs the dask extra: pip install 'dodgelab[dask]'" in shown
