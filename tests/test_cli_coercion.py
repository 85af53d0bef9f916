"""The CLI's direct option coercion gives what typer's pydantic adapter gives: the same
value (and type) or the same error, for every parameter of every command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import typer
import typer._coercion as co
from typer._click import Context
from typer._click.exceptions import BadParameter

from dodgelab import cli

ROOT = Path(__file__).resolve().parents[1]
VALUES = ["3", "0", "-2", "-0", "007", "1.5", "-0.25", "1e3", " 4", "4 ", "+5", "abc", "",
          "x.mcap", "sample_logs/smoke", "1_000", "nan", "inf", "99999999999999999999",
          "true", "no", 3, 0, 2.5, None]


def _params():
    group = typer.main.get_command(cli.app)
    todo = [(name, cmd) for name, cmd in group.commands.items()]  # type: ignore[attr-defined]
    while todo:
        name, cmd = todo.pop()
        if hasattr(cmd, "commands"):
            todo += [(f"{name} {n}", c) for n, c in cmd.commands.items()]
            continue
        for p in cmd.params:
            yield name, cmd, p


def _outcome(fn, value, param, ctx):
    try:
        got = fn(value, param=param, ctx=ctx)
    except BadParameter as exc:
        return ("error", exc.format_message())
    return ("value", type(got), repr(got) if not isinstance(got, list) else  # NaN == NaN
            [(type(g), repr(g)) for g in got])


def test_direct_coercion_equals_the_pydantic_adapter() -> None:
    checked = 0
    for name, cmd, p in _params():
        p._runtime_param = None
        lean = p.get_runtime_param()
        ref = co.build_runtime_param(p.type_descriptor)
        ctx = Context(cmd, info_name=name)
        multi = p.multiple or p.nargs == -1
        values = [(v,) for v in VALUES if v is not None] if multi else VALUES
        if multi:
            values += [("1", "x"), ("a.mcap", "b.mcap"), ()]
        for v in values:
            a = _outcome(lean.coerce, v, p, ctx)
            b = _outcome(ref.coerce, v, p, ctx)
            assert a == b, (name, p.name, v, a, b)
            checked += 1
    assert checked > 500


def test_the_direct_path_is_taken_for_plain_options() -> None:
    kinds = {type(p.get_runtime_param()).__name__ for _n, _c, p in _params()}
    assert kinds == {"Lean"}, kinds


def test_info_and_config_never_import_pydantic() -> None:
    code = ("import sys; from dodgelab.cli import main; sys.argv = ['dodgelab', 'config']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "assert 'pydantic' not in sys.modules, 'pydantic imported'\n"
            "sys.argv = ['dodgelab', 'info', 'sample_logs/smoke/smoke-0000.mcap']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "assert 'pydantic' not in sys.modules, 'pydantic imported'\n"
            "assert 'numba' not in sys.modules and 'scipy' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("args,fragment", [
    (["replay", "--jobs", "abc", "sample_logs/smoke"], "valid integer"),
    (["replay", "--jobs", "1.5", "sample_logs/smoke"], "valid integer"),
])
def test_a_bad_value_keeps_typers_message(args: list[str], fragment: str) -> None:
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and fragment in r.stderr, r.stderr
