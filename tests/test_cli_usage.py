"""Usage errors: exit 2 and one literal line, from typer's own exception types; every
module the package imports is a declared dependency (a plain install has it)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "dodgelab"


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dodgelab.cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=120)


@pytest.mark.parametrize("args", [
    ["--bogus"],
    ["replay", "--bogus", "x.mcap"],
    ["replay", "--jobs", "abc", "sample_logs/smoke"],
    ["info"],
    ["bench", "--only"],
    ["report", "ablation"],
])
def test_usage_error_is_exit_2_and_one_line(args: list[str]) -> None:
    r = run(*args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_bare_command_prints_help_and_exits_2() -> None:
    r = run()
    assert r.returncode == 2
    assert "Usage" in r.stdout and "replay" in r.stdout
    assert "Traceback" not in r.stderr


def test_version() -> None:
    from dodgelab import __version__

    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"dodgelab {__version__}"


def test_error_text_is_printed_literally(tmp_path: Path) -> None:
    """Rich markup must not eat ``[...]`` in paths or messages."""
    missing = tmp_path / "run[1]" / "[bold]x.mcap"
    r = run("info", str(missing))
    assert r.returncode == 3, r.stderr
    assert str(missing) in r.stderr, r.stderr


def test_every_command_has_help_with_an_example() -> None:
    from dodgelab.cli import app

    names = [c.name or c.callback.__name__ for c in app.registered_commands]
    groups = [g.name for g in app.registered_groups]
    assert "replay" in names and "report" in groups
    for name in names + groups:  # a group's own help too (export, report)
        r = run(name, "--help")
        assert r.returncode == 0, (name, r.stderr)
        assert "Example: dodgelab " in r.stdout, name


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(top-level modules imported at module level, imported anywhere) of one file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top: set[str] = set()
    anywhere: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            mods = {node.module.split(".")[0]}
        else:
            continue
        anywhere |= mods
    for node in tree.body:  # module level (a try/except ImportError guard counts as lazy)
        if isinstance(node, ast.Import):
            top |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            top.add(node.module.split(".")[0])
    return top, anywhere


def _dist_names(reqs: list[str]) -> set[str]:
    import re

    out = set()
    for r in reqs:
        out.add(re.split(r"[\s<>=!~\[;]", r, maxsplit=1)[0].lower().replace("_", "-"))
        # an extra of a dependency names its distributions: dask[distributed]
        out |= {x.strip().lower() for x in re.findall(r"\[([^\]]*)\]", r)[0].split(",")} \
            if "[" in r else set()
    return out


def test_every_imported_module_is_declared() -> None:
    """A module imported at module level must come from a required dependency; one from an
    extra only lazily (inside a function, where its absence is handled)."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    required = _dist_names(meta["dependencies"])
    extras = set().union(*(_dist_names(v) for v in meta["optional-dependencies"].values()))
    dists = {m: {d.lower().replace("_", "-") for d in ds}
             for m, ds in packages_distributions().items()}
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    problems = []
    for f in sorted(PKG.rglob("*.py")):
        top, anywhere = _imports(f)
        for mod in sorted(anywhere - stdlib - {"dodgelab"}):
            owners = dists.get(mod, set())
            rel = f.relative_to(ROOT)
            if owners & required:
                continue
            if owners & extras:
                if mod in top:
                    problems.append(f"{rel}: {mod} (an extra) imported at module level")
                continue
            problems.append(f"{rel}: {mod} is not a declared dependency "
                            f"(distribution {sorted(owners) or 'unknown'})")
    assert not problems, "\n".join(problems)


def test_flags_show_no_value_metavar() -> None:
    r = run("replay", "--help")
    assert r.returncode == 0
    assert "<bool>" not in r.stdout and "--strict" in r.stdout
    assert "<int>" in r.stdout  # an option that takes a value keeps its type
    assert "<list[" not in r.stdout  # a repeatable one shows one value's type
    assert re.search(r"--topic +<str>", r.stdout)
    r = run("report", "ablation", "--help")  # a repeatable Path shows as a single one does
    assert re.search(r"--from-results +<path>", r.stdout) and "<Path>" not in r.stdout


@pytest.mark.parametrize("cmd", [
    ["replay", "{suite}", "--out", "{out}"],
    ["report", "ablation", "{suite}", "--planners", "hover", "--out", "{out}"],
    ["sweep", "{suite}", "--planners", "hover", "--param", "threat.alpha=1", "--out", "{out}"],
])
def test_a_path_traversing_trial_id_is_exit_8_and_writes_nothing(tmp_path: Path,
                                                                 cmd: list[str]) -> None:
    import json

    suite = tmp_path / "in" / "suite.json"
    suite.parent.mkdir()
    suite.write_text(json.dumps({"trials": [{"trial_id": "../escape", "file": str(
        ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap")}]}))
    out = tmp_path / "out"
    r = run(*[c.format(suite=suite, out=out) for c in cmd])
    assert r.returncode == 8, r.stderr
    assert "trial_id" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_sweep_param_values_pass_the_config_checks(tmp_path: Path) -> None:
    """``--param`` values get the bounds a config file or --set gets: exit 8, nothing run."""
    out = tmp_path / "sweep"
    r = run("sweep", str(ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"), "--planners",
            "hover", "--param", "sim.uav_lag_s=0,0.1", "--out", str(out))
    assert r.returncode == 8, r.stderr
    assert "uav_lag_s" in r.stderr and not out.exists()
