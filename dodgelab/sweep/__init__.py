"""``dodgelab sweep``: parameters × planners × trials, streamed to a resumable JSONL.

A sweep is the cross product of ``--param SECTION.KEY=V1,V2,...`` values, planners and
trials. Each task is a :class:`dodgelab.runner.TrialTask` (log path, trial id, planner,
``{param: value}``, factors, seed and the base config as a dict); the runner's worker
rebuilds the config, runs :func:`dodgelab.sim.replay.run_replay`, scores the trace with
:func:`dodgelab.metrics.result.build_result` and returns the ``result.json``
dict plus ``params`` and a stable ``key`` (:func:`task_key`). Results are appended to
``DIR/results.jsonl`` as they finish (one fsync'd line each, see
:mod:`dodgelab.sweep.jsonl`); a rerun skips finished keys. ``DIR/sweep.json`` records
the command and the grid.

Parameter names are config names (``threat.alpha``, ``perception.theta_a``,
``planning.w_d``). ``uad.KEY`` is accepted as an alias of ``threat.KEY`` or
``planning.KEY`` — whichever section has ``KEY`` (UAD = the ivory threat model and the
trajectory optimisation); an ambiguous or unknown alias is an error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import shutil
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dodgelab.config import Config, apply_overrides, check_values, parse_assignment
from dodgelab.errors import ConfigError, DodgelabError, UsageError
from dodgelab.runner import DASK_MISSING as DASK_MISSING  # re-exported: the runner's
from dodgelab.runner import EXECUTORS, Pause, TrialTask, group_tasks, iter_groups
from dodgelab.runner import dask_installed as dask_installed  # re-exported: the runner's
from dodgelab.runner import nest as nest  # re-exported: the runner's, for sweep users
from dodgelab.runner import run_task as run_task
from dodgelab.sweep.jsonl import ResultLog, SweepBusyError

#: ``ALIAS.KEY`` -> ``SECTION.KEY`` for the first section (in order) that has ``KEY``.
SECTION_ALIASES: dict[str, tuple[str, ...]] = {"uad": ("threat", "planning")}

Runner = Callable[[TrialTask], dict[str, Any]]
Progress = Callable[[int, int], None]


def resolve_name(name: str) -> str:
    """``uad.alpha`` -> ``threat.alpha``; a real ``SECTION.KEY`` is returned as is."""
    sec, dot, key = name.strip().partition(".")
    if not dot or not sec or not key:
        raise ConfigError(f"parameter {name!r}: expected SECTION.KEY, e.g. threat.alpha")
    if sec not in SECTION_ALIASES:
        return f"{sec}.{key}"
    cfg = Config()
    hits = [s for s in SECTION_ALIASES[sec]
            if key in {f.name for f in dataclasses.fields(getattr(cfg, s))}]
    if not hits:
        raise ConfigError(f"parameter {name!r}: no {key!r} in "
                          f"{' or '.join(SECTION_ALIASES[sec])} (see `dodgelab config`)")
    if len(hits) > 1:
        raise ConfigError(f"parameter {name!r} is ambiguous: {' and '.join(hits)} both have "
                          f"{key!r}; write {hits[0]}.{key} or {hits[1]}.{key}")
    return f"{hits[0]}.{key}"


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets/quotes: ``0.5,[1,2],"a,b"`` -> 3 values."""
    out, depth, cur, quote = [], 0, [], ""
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return [v.strip() for v in out]


def _toml_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _coerced(name: str, value: Any) -> Any:
    """Validate ``name = value`` against the config and return the coerced value."""
    sec, key = name.split(".", 1)
    cfg = apply_overrides(Config(), {sec: {key: value}}, source=f"--param {name}")
    check_values(cfg)  # the same bounds as a config file or --set (exit 8, before any run)
    return getattr(getattr(cfg, sec), key)


def parse_param(text: str) -> tuple[str, str, list[Any]]:
    """``'uad.alpha=0.5,1,2'`` -> ``('uad.alpha', 'threat.alpha', [0.5, 1.0, 2.0])``.

    Values are TOML (numbers, booleans, quoted strings, lists); bare words are strings.
    Each is checked and coerced through the config (``1`` for a float field is ``1.0``).
    """
    if "=" not in text:
        raise UsageError(f"--param {text!r}: expected SECTION.KEY=V1,V2,... "
                         "e.g. threat.alpha=0.5,1,2")
    lhs, rhs = text.split("=", 1)
    given = lhs.strip()
    name = resolve_name(given)
    raw = [v for v in _split_values(rhs) if v]
    if not raw:
        raise UsageError(f"--param {text!r}: no values after '='")
    values = [_coerced(name, _toml_value(v)) for v in raw]
    if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
        raise UsageError(f"--param {text!r}: a value is repeated")
    return given, name, values


def resolve_sets(sets: Sequence[str] | None) -> list[str]:
    """``--set`` assignments with ``uad.*`` aliases resolved (for :func:`load_config`)."""
    out = []
    for s in sets or []:
        sec, key, _ = parse_assignment(s)
        name = resolve_name(f"{sec}.{key}")
        out.append(f"{name}={s.split('=', 1)[1]}")
    return out


def task_key(trial: str, planner: str, params: dict[str, Any], seed: int) -> str:
    """Stable id of one task: sha256 of (trial, planner, sorted params, seed), 16 hex."""
    blob = json.dumps({"trial": trial, "planner": planner,
                       "params": sorted([k, v] for k, v in params.items()), "seed": seed},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:16]


@dataclass
class SweepOutcome:
    """What a sweep did: the results file, and how many tasks were total/skipped/run."""

    path: Path
    total: int
    skipped: int
    ran: int
    failed: int


def build_tasks(specs: Sequence[Any], grid: dict[str, list[Any]], planners: Sequence[str],
                base: Config, seed: int = 0) -> list[TrialTask]:
    """The cross product params × planners × trials, in a stable order."""
    names = list(grid)
    base_dict = base.to_dict()
    tasks = []
    for combo in itertools.product(*(grid[n] for n in names)):
        params = dict(zip(names, combo, strict=True))
        for planner in planners:
            for s in specs:
                tasks.append(TrialTask(task_key(s.trial, planner, params, seed),
                                       str(Path(s.log).resolve()), s.trial, planner, params,
                                       dict(s.factors), seed, base_dict, keyed=True))
    return tasks


def _first_missing(path: Path) -> Path | None:
    """The outermost of ``path`` and its parents that does not exist yet (None if
    ``path`` exists): what ``mkdir(parents=True)`` will create."""
    if path.exists():
        return None
    top = path
    for parent in path.parents:
        if parent.exists():
            break
        top = parent
    return top


def _has_results(out_dir: Path) -> bool:
    """Whether ``out_dir/results.jsonl`` holds any byte (a finished task's line)."""
    try:
        return (out_dir / "results.jsonl").stat().st_size > 0
    except OSError:
        return False


def run_sweep(inputs: Sequence[Path], params: Sequence[str], planners: Sequence[str],
              out_dir: Path, executor: str = "local", scheduler: str | None = None,
              jobs: int = 2, progress: Progress | None = None, config: Config | None = None,
              seed: int = 0, command: str = "", runner: Runner | None = None,
              pause: Pause | None = None) -> SweepOutcome:
    """Run (or resume) a sweep into ``out_dir``; see the module docstring.

    Tasks run through :mod:`dodgelab.runner` (warm local workers or Dask; the planners of
    one trial and grid point share one perception pass). ``runner`` replaces the replay
    of one task (tests inject a cheap, module-level function; it must be importable by
    the workers). ``progress(done, total)`` is called once at
    the start (finished tasks count as done) and after every result. ``pause`` stops the
    caller's background threads while local workers are forked
    (:func:`dodgelab.runner.iter_local`).
    """
    from dodgelab.sim.batch import collect_trials

    if executor not in EXECUTORS:
        raise UsageError(f"--executor {executor!r}: use one of {', '.join(EXECUTORS)}")
    if scheduler and executor != "dask":
        raise UsageError("--scheduler only applies with --executor dask")
    if executor == "dask" and not dask_installed():  # before anything is written
        raise UsageError(DASK_MISSING)
    if not planners:
        raise UsageError("--planners: give at least one planner")
    base = config or Config()
    grid: dict[str, list[Any]] = {}
    aliases: dict[str, str] = {}
    for p in params:
        given, name, values = parse_param(p)
        if name in grid:
            raise UsageError(f"--param {name} given twice; list all its values in one --param")
        grid[name] = values
        if given != name:
            aliases[given] = name
    specs = collect_trials(list(inputs))
    if not specs:
        raise UsageError("no trials to sweep")
    tasks = build_tasks(specs, grid, list(planners), base, seed)
    out_dir = Path(out_dir)
    created = _first_missing(out_dir)
    try:
        return _sweep_into(out_dir, tasks, specs, grid, aliases, list(planners), base, seed,
                           executor, scheduler, jobs, progress, command, runner, pause)
    except DodgelabError as exc:
        # a user error before any result (e.g. an unreachable Dask scheduler): a folder
        # this call made is removed again, so it leaves no partial output — unless another
        # sweep holds its lock: that one made it too and is writing there
        if created is not None and not isinstance(exc, SweepBusyError) \
                and not _has_results(out_dir):
            shutil.rmtree(created, ignore_errors=True)
        raise


def _sweep_into(out_dir: Path, tasks: list[TrialTask], specs: Sequence[Any],
                grid: dict[str, list[Any]], aliases: dict[str, str], planners: list[str],
                base: Config, seed: int, executor: str, scheduler: str | None, jobs: int,
                progress: Progress | None, command: str, runner: Runner | None,
                pause: Pause | None) -> SweepOutcome:
    """:func:`run_sweep` once its arguments are checked: write ``out_dir``."""
    from dodgelab.sim.batch import atomic_write

    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out_dir / "sweep.json"
    meta = {"schema": "dodgelab.sweep/1", "command": command, "params": grid,
            "aliases": aliases, "planners": list(planners), "seed": seed,
            "base_config_hash": base.hash(), "executor": executor, "scheduler": scheduler,
            "tasks": len(tasks),
            "trials": [{"trial": s.trial, "log": str(s.log), "factors": s.factors}
                       for s in specs], "history": []}
    with ResultLog(out_dir / "results.jsonl") as log:
        if meta_path.is_file():
            try:
                old = json.loads(meta_path.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError):
                old = {}
            if old.get("base_config_hash") not in (None, base.hash()):
                raise UsageError(f"{out_dir} holds a sweep with another base config "
                                 f"({old['base_config_hash']} vs {base.hash()}); keys would "
                                 "not tell them apart — use another --out")
            meta["history"] = [*old.get("history", []),
                               {k: old.get(k) for k in ("command", "params", "planners")}]
        atomic_write(meta_path, json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n")
        todo = [t for t in tasks if t.key not in log.keys]
        done = len(tasks) - len(todo)
        skipped = done
        if progress:
            progress(done, len(tasks))
        # the planners of one trial and grid point perceive once (one task group); the
        # groups go out trial by trial, so a warm worker's perception of a trial serves
        # its next grid point too (the results file is in completion order anyway)
        if runner is None:
            groups = sorted(group_tasks(todo), key=lambda g: g[0].log)
        else:
            groups = [[t] for t in todo]
        stream = iter_groups(groups, executor, jobs, scheduler, runner, pause)
        ran = failed = 0
        try:
            for _gi, results in stream:
                for res in results:
                    if log.append(res):
                        ran += 1
                        failed += bool(res.get("error"))
                    done += 1
                    if progress:
                        progress(done, len(tasks))
        finally:
            close = getattr(stream, "close", None)
            if close:
                close()
    return SweepOutcome(out_dir / "results.jsonl", len(tasks), skipped, ran, failed)
