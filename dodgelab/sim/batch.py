"""Replay to files: one trial to a folder; the trials of a folder of logs or a suite.

Many trials run through :mod:`dodgelab.runner` (``replay`` batches, ``report ablation``
and ``sweep`` alike), which calls :func:`replay_to_dir` and :func:`guarded` here.

``replay_to_dir`` writes ``result.json`` (schema ``dodgelab/schemas/result.schema.json``),
``outputs.mcap``, ``trace.npz`` (the compact trace ``dodgelab view`` shows, see
:mod:`dodgelab.export.view`), optionally ``replay.rrd``, and ``timing.json`` (measured wall-clock
figures, which are not deterministic and so are kept out of ``result.json``). Every
file is written under a temporary name and renamed.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dodgelab.config import Config, check_trial_id
from dodgelab.errors import ConfigError, DodgelabError, InputNotFoundError, UsageError
from dodgelab.fileio import atomic_write as atomic_write  # re-exported for callers
from dodgelab.fileio import dumps as dumps

if TYPE_CHECKING:
    from dodgelab.sim.replay import PerceptionCache

RESULT_SCHEMA = Path(__file__).resolve().parents[1] / "schemas" / "result.schema.json"


@functools.cache
def _result_validator() -> Any:
    """The result schema's validator, built (and the schema checked) once per process."""
    import jsonschema

    schema = json.loads(RESULT_SCHEMA.read_text(encoding="utf-8"))
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


@functools.cache
def _result_check() -> Callable[[Any], bool] | None:
    """The result schema as a yes/no check (:mod:`dodgelab.metrics.jsoncheck`), or None
    when the schema uses a keyword that check does not implement."""
    from dodgelab.metrics.jsoncheck import UnsupportedSchemaError, compile_check

    try:
        return compile_check(json.loads(RESULT_SCHEMA.read_text(encoding="utf-8")))
    except UnsupportedSchemaError:
        return None


def validate_result(result: dict[str, Any]) -> None:
    """Validate against ``dodgelab/schemas/result.schema.json`` (raises ValueError with the
    most relevant error, as ``jsonschema.validate`` picks it). A valid result is
    recognised without importing jsonschema; an invalid one gets jsonschema's message."""
    check = _result_check()
    if check is not None and check(result):
        return
    from jsonschema.exceptions import best_match

    err = best_match(_result_validator().iter_errors(result))
    if err is not None:
        raise ValueError(f"result.json does not match its schema: {err.message}") from None


def recording_id(trial: str, planner: str, seed: int, config_hash: str) -> str:
    """A deterministic Rerun recording id for (trial, planner, seed, config)."""
    h = hashlib.sha256(f"{trial}|{planner}|{seed}|{config_hash}".encode()).hexdigest()
    return f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}"


def replay_to_dir(log: Path, out_dir: Path, planner: str | None = None,
                  keypoints: str = "recorded",
                  config: Config | None = None, topics: dict[str, str] | None = None,
                  seed: int = 0, rerun: bool = True, strict: bool = False,
                  keypoint_options: dict[str, Any] | None = None,
                  factors: dict[str, Any] | None = None, trial: str | None = None,
                  system: str = "papt-uad",
                  cache: PerceptionCache | None = None) -> dict[str, Any]:
    """Replay ``log`` and write its outputs into ``out_dir``; returns the result dict.

    ``cache``: a :class:`~dodgelab.sim.replay.PerceptionCache` shared by the replays of
    one trial with several planners (see :func:`~dodgelab.sim.replay.run_replay`)."""
    from dodgelab.export.outputs_mcap import write_outputs_mcap
    from dodgelab.metrics.result import build_result
    from dodgelab.sim.replay import run_replay

    cfg = config or Config()
    trace = run_replay(log, planner=planner, keypoints=keypoints, config=cfg, topics=topics,
                       seed=seed, keep_frames=rerun, strict=strict,
                       keypoint_options=keypoint_options, trial=trial, system=system,
                       cache=cache)
    result = build_result(trace, cfg, factors)
    validate_result(result)
    out_dir.mkdir(parents=True, exist_ok=True)  # only once there is something to write
    write_outputs_mcap(trace, out_dir / "outputs.mcap")
    from dodgelab.export.view import write_trace_npz

    write_trace_npz(trace, out_dir / "trace.npz")  # what `dodgelab view` shows
    if rerun:
        from dodgelab.export.rerun import write_rrd

        write_rrd(trace, trace.frames, out_dir / "replay.rrd",
                  recording_id=recording_id(result["trial"], result["planner"], seed,
                                            result["config_hash"]))
    atomic_write(out_dir / "timing.json", json.dumps(trace.timing, indent=2, sort_keys=True,
                                                     default=float) + "\n")
    atomic_write(out_dir / "result.json", dumps(result))
    return result


@dataclass(frozen=True)
class TrialSpec:
    """One trial to replay: the log, its id and the factors (from a suite.json)."""

    trial: str
    log: Path
    factors: dict[str, Any]


def collect_trials(inputs: list[Path]) -> list[TrialSpec]:
    """Logs, folders of logs, or ``suite.json`` files -> trials, in a stable order."""
    specs: list[TrialSpec] = []
    for inp in inputs:
        if not inp.exists():
            raise InputNotFoundError(f"{inp}: no such file or folder")
        if inp.is_file() and inp.suffix == ".json":
            specs.extend(_suite_trials(inp))
        elif inp.is_dir() and (inp / "suite.json").is_file():
            specs.extend(_suite_trials(inp / "suite.json"))
        elif inp.is_dir() and not (inp / "metadata.yaml").is_file():
            logs = sorted([*inp.glob("*.mcap"), *inp.glob("*.bag"),
                           *[d for d in inp.iterdir() if (d / "metadata.yaml").is_file()]])
            if not logs:
                raise InputNotFoundError(f"{inp}: no recordings (.mcap, .bag, rosbag2 folders)")
            specs.extend(TrialSpec(trial_id(p), p, {}) for p in logs)
        else:
            specs.append(TrialSpec(trial_id(inp), inp, {}))
    seen: set[str] = set()
    for s in specs:
        if s.trial in seen:
            raise UsageError(f"two inputs have the trial id {s.trial!r}; rename one")
        seen.add(s.trial)
    return specs


def trial_id(p: Path) -> str:
    """The trial id of a log: its file or folder name without ``.mcap`` / ``.bag``."""
    return p.name.removesuffix(".mcap").removesuffix(".bag")


def _suite_trials(path: Path) -> list[TrialSpec]:
    try:
        suite = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})") from None
    trials = suite.get("trials") if isinstance(suite, dict) else None
    if not isinstance(trials, list):
        raise ConfigError(f"{path}: a suite index needs a 'trials' list")
    out = []
    for t in trials:
        f = t.get("file") or t.get("path")
        tid = t.get("trial_id") or t.get("trial") or t.get("id")
        if not f or not tid:
            raise ConfigError(f"{path}: every trial needs 'trial_id' and 'file'")
        factors = {k: v for k, v in t.items()
                   if k not in ("file", "path", "trial", "trial_id", "id")}
        # the id names the trial's output folder: it must stay inside --out (replay,
        # report ablation and sweep alike)
        out.append(TrialSpec(check_trial_id(str(tid), str(path)), path.parent / f, factors))
    return out


def guarded(replay: Callable[[], dict[str, Any]], trial: str, log: str, system: str,
            planner: str | None, config_hash: str, factors: dict[str, Any], seed: int = 0
            ) -> dict[str, Any]:
    """``replay()``'s result, or, when it raises (a user-causable error or a bug), the
    :func:`failure_result` saying so: one broken trial never stops a batch, report or
    sweep."""
    try:
        return replay()
    except DodgelabError as exc:
        msg = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - one broken trial must not stop the batch
        msg = f"internal error {type(exc).__name__}: {exc}"
    return failure_result(trial, log, system, planner, config_hash, factors, msg, seed)


def failure_result(trial: str, log: str, system: str, planner: str | None, config_hash: str,
                   factors: dict[str, Any], msg: str, seed: int = 0) -> dict[str, Any]:
    """A result line for a trial whose replay raised: ``scoring.status = replay_error``,
    unscored (``success`` null), with its error; counted in ``errors``, never in rates.

    Shared by ``replay`` batches, ``report ablation`` and ``sweep``.
    """
    from dodgelab.sim.trace import EVENT_KEYS
    from dodgelab.systems import default_planner

    return {"schema": "dodgelab.result/1", "trial": trial, "log": log,
            "planner": planner or _default_planner(system, default_planner), "system": system,
            "seed": seed,
            "config_hash": config_hash, "deterministic": True,
            "d_min_m": None, "success": None, "error": msg, "events": dict.fromkeys(EVENT_KEYS),
            "triggers": [],
            "latency_ms": {}, "planner_stats": {"solves": 0, "evaluations": 0, "solve_ms": {}},
            "scoring": {"available": False, "status": "replay_error", "reason": msg,
                        "failure": None}, "factors": factors}


def _default_planner(system: str, lookup: Any) -> str:
    try:
        return str(lookup(system))
    except DodgelabError:
        return "?"
