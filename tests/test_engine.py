"""The engine knows no system: systems and planners are driven through their protocols,
latency is charged by one model from what a planner reports, and the layers import
downwards only."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "dodgelab"
SMOKE0 = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"


def _fake_install(site: Path, dist: str, group: str, name: str, target: str) -> None:
    """What pip leaves behind for an entry point: a .dist-info with entry_points.txt."""
    info = site / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n{name} = {target}\n")


def _cli(*args: str, pythonpath: list[Path]) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in pythonpath] + [str(ROOT)])
    return subprocess.run([sys.executable, "-m", "dodgelab.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=600)


def test_run_replay_names_no_system() -> None:
    src = (PKG / "sim" / "replay.py").read_text(encoding="utf-8")
    tree = ast.parse(src)
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "run_replay")
    body = ast.Module(body=fn.body, type_ignores=[])  # the default argument aside
    strings = {n.value for n in ast.walk(body) if isinstance(n, ast.Constant)
               and isinstance(n.value, str)}
    assert not strings & {"papt-uad", "lu2022"}, "run_replay names a system"
    names = {n.id for n in ast.walk(body) if isinstance(n, ast.Name)}
    assert "baseline" not in names


def test_a_toy_system_is_one_file_plus_an_entry_point(tmp_path: Path) -> None:
    site = tmp_path / "site"
    _fake_install(site, "toy_system_pkg", "dodgelab.systems", "toy", "toy_system:ToySystem")
    out = tmp_path / "out"
    r = _cli("replay", str(SMOKE0), "--system", "toy", "--out", str(out), "--no-rerun",
             pythonpath=[site, ROOT / "tests"])
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["system"] == "toy" and res["planner"] == "hover"
    assert res["label"] == "a toy system from the tests"
    assert res["latency_ms"] == {"toy": {"p50": 50.0, "p95": 50.0, "max": 50.0}}
    # the engine ran the toy's risk test on outputs visible from 1.0 s (+ 50 ms latency)
    assert res["events"]["risk_detected"] is not None
    assert 1.0 <= res["events"]["risk_detected"] <= 1.0 + 0.05 + 0.04
    # a planner the toy cannot drive is refused before any output
    out2 = tmp_path / "out2"
    r2 = _cli("replay", str(SMOKE0), "--system", "toy", "--planner", "lu2022", "--out",
              str(out2), pythonpath=[site, ROOT / "tests"])
    assert r2.returncode == 2 and not out2.exists(), r2.stderr


def test_latency_model_charges_from_the_planner_report() -> None:
    from dodgelab.config import SimConfig
    from dodgelab.planning.protocol import PlannerReport
    from dodgelab.sim.latency import LatencyModel

    sim = SimConfig()
    lm = LatencyModel(sim)
    spent = PlannerReport(5, 40, 3.0).minus(PlannerReport(4, 10, 1.0))
    assert (spent.solves, spent.evaluations) == (1, 30)
    assert lm.plan_ms(spent, 123.0) == pytest.approx(sim.latency_plan_ms
                                                     + 30 * sim.latency_plan_per_eval_ms)
    assert not lm.used_wall_clock
    # a planner that counts no evaluations pays its measured time, scaled; not repeatable
    assert lm.plan_ms(PlannerReport(1, None, 0.0), 10.0) == pytest.approx(
        10.0 * sim.latency_wall_scale)
    assert lm.used_wall_clock
    assert lm.perception_ms({"a": 20.0, "b": 6.4}, 99.0) == pytest.approx(26.4)


def _pip_target(tmp_path: Path) -> Path:
    import shutil

    site = tmp_path / "site"
    src = tmp_path / "planner_plugin"  # a copy: building leaves build/ and egg-info behind
    shutil.copytree(ROOT / "examples" / "planner_plugin", src,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                        "--no-build-isolation", "--target", str(site), str(src)],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        pytest.fail(f"the example plug-in does not install: {r.stderr[-2000:]}")
    return site


def test_example_plugin_installs_and_is_charged_like_uad(tmp_path: Path) -> None:
    """``examples/planner_plugin`` installs (pip, as a user would), runs in replay, report
    ablation and sweep, and pays latency_plan_ms + evaluations x per-evaluation cost."""
    from dodgelab.config import Config

    site = _pip_target(tmp_path)
    assert list(site.glob("dodgelab_sidestep_planner-*.dist-info"))
    sim = Config().sim
    out = tmp_path / "replay"
    r = _cli("replay", str(SMOKE0), "--planner", "sidestep", "--out", str(out), "--no-rerun",
             pythonpath=[site])
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    ps = res["planner_stats"]
    assert res["planner"] == "sidestep" and res["deterministic"] is True
    assert ps["solves"] >= 1 and ps["evaluations"] == 16 * ps["solves"]
    assert ps["solve_ms_source"] == "latency model"
    assert ps["solve_ms"]["p50"] == pytest.approx(sim.latency_plan_ms
                                                  + 16 * sim.latency_plan_per_eval_ms)
    rep = tmp_path / "report"
    r = _cli("report", "ablation", str(SMOKE0), "--planners", "sidestep,hover", "--out",
             str(rep), pythonpath=[site])
    assert r.returncode == 0, r.stderr
    assert re.search(r"\bsidestep\b", (rep / "report.md").read_text())
    sw = tmp_path / "sweep"
    r = _cli("sweep", str(SMOKE0), "--planners", "sidestep", "--param",
             "threat.safety_radius_m=0.3,0.5", "--out", str(sw), pythonpath=[site])
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in (sw / "results.jsonl").read_text().splitlines() if x]
    assert len(lines) == 2 and {x["planner"] for x in lines} == {"sidestep"}


def _is_module(name: str) -> bool:
    base = ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _module_imports() -> dict[str, set[str]]:
    """module -> dodgelab modules it imports at module level (lazy imports excluded)."""
    graph: dict[str, set[str]] = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(ROOT).with_suffix("")
        mod = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        deps: set[str] = set()
        for node in ast.parse(f.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # ``from pkg import sub`` needs the submodule; ``from pkg import name``
                # needs the package's __init__
                subs = [f"{node.module}.{a.name}" for a in node.names]
                names = [x for x in subs if _is_module(x)]
                if len(names) < len(subs):
                    names.append(node.module)
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            deps |= {n for n in names if n.startswith("dodgelab")}
        graph[mod] = deps
    mods = set(graph)
    return {m: {d for d in ds if d in mods} for m, ds in graph.items()}


def _all_imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (depth-first), or None."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return path[path.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_import_graph_has_no_cycle() -> None:
    cycle = find_cycle(_module_imports())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize("layer", ["planning", "perception", "threat"])
def test_core_layers_import_nothing_above_them(layer: str) -> None:
    above = ("dodgelab.sim", "dodgelab.report", "dodgelab.cli", "dodgelab.systems",
             "dodgelab.sweep", "dodgelab.export")
    bad = []
    for f in sorted((PKG / layer).rglob("*.py")):
        for m in _all_imports(f):
            if m.startswith(above):
                bad.append(f"{f.relative_to(ROOT)} imports {m}")
    assert not bad, "\n".join(bad)


def test_report_reads_no_recording_and_runs_no_replay() -> None:
    """``report/`` is results in, documents out: no reader, no replay, no runner, nowhere in
    its files (lazy imports included)."""
    forbidden = ("dodgelab.log", "dodgelab.sim.replay", "dodgelab.sim.batch", "dodgelab.runner",
                 "dodgelab.sweep", "dodgelab.systems", "dodgelab.planning", "dodgelab.synth",
                 "dodgelab.cli")
    bad = [f"{f.relative_to(ROOT)} imports {m}" for f in sorted((PKG / "report").rglob("*.py"))
           for m in sorted(_all_imports(f)) if m.startswith(forbidden)]
    assert not bad, "\n".join(bad)
    # and the walker sees lazy imports: the runner's lazy import of the replay is found
    assert "dodgelab.sim.replay" in _all_imports(PKG / "runner.py")
