"""Suites of synthetic trials defined as data (``dodgelab/suites/*.json``).

A suite file is validated against ``dodgelab/schemas/suite.schema.json``::

    {"name": "grid", "description": "...", "defaults": {<scenario fields>},
     "synth_config": {<SynthConfig overrides>},
     "groups": [{"name": "...", "set": {...}, "factors": {"distance_m": [3, 4]},
                 "sample": {"angle_deg": {"uniform": [-30, 30]}, "hand": {"choice": [...]}},
                 "repeat": 21}]}

Each group expands to the cartesian product of its ``factors`` (in file order) times
``repeat``; ``sample`` fields are drawn per trial from the trial's own seed. Trial
``i`` of the whole suite gets ``index = i`` and seed ``SeedSequence(seed, (i,))``.
"""

from __future__ import annotations

import itertools
import json
import os
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np

from dodgelab.config import SynthConfig
from dodgelab.errors import ConfigError
from dodgelab.synth.scenario import Scenario

PACKAGE = Path(__file__).resolve().parents[1]  # suites and schemas are package data
SUITE_DIR = PACKAGE / "suites"
SCHEMA_DIR = PACKAGE / "schemas"
#: The built-in suites: every ``dodgelab/suites/*.json`` file, by name.
SUITE_NAMES = tuple(sorted(f.stem for f in SUITE_DIR.glob("*.json")))


def _schema(name: str) -> dict[str, Any]:
    return json.loads((SCHEMA_DIR / name).read_text(encoding="utf-8"))


def _validate(data: Any, schema_name: str, where: str) -> None:
    v = jsonschema.Draft202012Validator(_schema(schema_name))
    errs = sorted(v.iter_errors(data), key=lambda e: list(e.absolute_path))
    if errs:
        e = errs[0]
        loc = "/".join(str(x) for x in e.absolute_path) or "(top level)"
        raise ConfigError(f"{where}: {loc}: {e.message}")


def load_suite(name_or_path: str | Path) -> dict[str, Any]:
    """Load and validate a suite by name (``smoke``...) or path to a suite JSON file."""
    p = Path(name_or_path)
    if not p.suffix and str(name_or_path) in SUITE_NAMES or not p.exists() and \
            (SUITE_DIR / f"{name_or_path}.json").is_file():
        p = SUITE_DIR / f"{name_or_path}.json"
    if not p.is_file():
        raise ConfigError(f"suite {name_or_path!r} not found; use one of "
                          f"{', '.join(SUITE_NAMES)} or a path to a suite .json file")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"suite file {p} is not valid JSON: {exc}") from None
    _validate(data, "suite.schema.json", f"suite file {p}")
    synth_config(data)  # check the overrides early
    return data


def synth_config(suite: dict[str, Any]) -> SynthConfig:
    """SynthConfig with the suite's ``synth_config`` overrides applied and validated
    (types, finiteness, bounds: :func:`dodgelab.config.check_values`)."""
    from dodgelab.config import Config, apply_overrides, check_values

    over = suite.get("synth_config", {})
    if not isinstance(over, dict):
        raise ConfigError(f"suite {suite.get('name')}: synth_config must be a table")
    cfg = apply_overrides(Config(), {"synth": over},
                          source=f"suite {suite.get('name')}: synth_config")
    check_values(cfg)
    return cfg.synth


def _draw(spec: dict[str, Any], rng: np.random.Generator) -> Any:
    if "choice" in spec:
        return spec["choice"][int(rng.integers(len(spec["choice"])))]
    lo, hi = spec["uniform"]
    return float(np.round(rng.uniform(lo, hi), 3))


def expand_suite(suite: dict[str, Any], seed: int) -> list[Scenario]:
    """Every trial of ``suite`` as a :class:`Scenario`, deterministic in ``seed``."""
    name = suite["name"]
    out: list[Scenario] = []
    defaults = dict(suite.get("defaults", {}))
    for g in suite["groups"]:
        keys = list(g.get("factors", {}))
        combos = list(itertools.product(*[g["factors"][k] for k in keys])) or [()]
        for combo in combos:
            for _ in range(int(g.get("repeat", 1))):
                i = len(out)
                d = dict(defaults)
                d.update(g.get("set", {}))
                d.update(dict(zip(keys, combo, strict=True)))
                # factor draws use their own child of the trial seed (not the synthesis one)
                rng = np.random.default_rng(
                    np.random.SeedSequence(int(seed), spawn_key=(i, 1_000_003)))
                for k, spec in g.get("sample", {}).items():
                    d[k] = _draw(spec, rng)
                d.update(trial_id=f"{name}-{i:04d}", suite=name, index=i, seed=int(seed))
                tags = dict(d.get("tags", {}))
                tags["group"] = g.get("name", "")
                d["tags"] = tags
                out.append(Scenario.from_dict(d, where=f"suite {name} group {g.get('name')}"))
    return out


def trial_factors(s: Scenario, file: str) -> dict[str, Any]:
    """The row of ``suite.json`` for one trial: id, file and every factor."""
    return {"trial_id": s.trial_id, "index": s.index, "file": file, "kind": s.kind,
            "distance_m": s.distance_m if s.kind != "tracking" else None,
            "speed_band": s.speed_band if s.kind != "tracking" else None,
            "speed_mps": s.speed(), "speed_mode": s.speed_mode, "angle_deg": s.angle_deg,
            "hand": s.hand, "motion": s.motion if s.kind != "tracking" else None,
            "windup": s.windup, "thrower": s.thrower, "projectile": s.projectile,
            "occlusion": s.occlusion, "gesture": s.gesture, "lighting": s.lighting,
            "attackers": s.attackers,
            "uav_speed_mps": s.uav_speed_mps if s.kind == "flight" else 0.0,
            "duration_s": s.duration_s, "transport": s.transport, "group": s.tags.get("group")}


def _one(args: tuple[dict[str, Any], str, str | None, bool]) -> dict[str, Any]:
    from dodgelab.synth.record import synth_trial

    sd, path, transport, noise = args
    cfg_over = sd.pop("_synth_config")
    scn = Scenario.from_dict(sd)
    cfg = synth_config({"synth_config": cfg_over})
    rec = synth_trial(scn, path, cfg=cfg, transport=transport, noise=noise)
    return {"miss_distance_m": [t["miss_distance_m"] for t in rec["throws"]],
            "release_speed_mps": [t["release_speed_mps"] for t in rec["throws"]]}


def _one_cv2_thread() -> None:
    """Pool workers: OpenCV on one thread. The workers already fill the cores, and
    OpenCV's threads on a synthetic frame's small operations cost ~40 % more CPU for
    no gain in wall time."""
    import cv2

    cv2.setNumThreads(1)


def _atomic_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def synth_suite(name_or_path: str | Path, seed: int, out_dir: str | Path, jobs: int = 1,
                progress: Callable[[int, int], None] | None = None,
                transport: str | None = None, only: list[int] | None = None) -> Path:
    """Write every trial of a suite as ``out_dir/<trial_id>.mcap`` plus ``out_dir/suite.json``.

    ``transport`` (``raw``/``compressed``) overrides the suite's; ``jobs > 1`` uses a
    process pool and gives identical files. ``progress(done, total)`` is called per trial.
    Returns the path of ``suite.json``.
    """
    suite = load_suite(name_or_path)
    cfg_over = suite.get("synth_config", {})
    trials = expand_suite(suite, seed)
    if only is not None:
        trials = [trials[i] for i in only]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    work = []
    for s in trials:
        d = s.to_dict()
        d["_synth_config"] = cfg_over
        work.append((d, str(out / f"{s.trial_id}.mcap"), transport, True))
    results: list[dict[str, Any]] = []
    if jobs > 1 and len(work) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(jobs, initializer=_one_cv2_thread) as pool:
            for i, r in enumerate(pool.imap(_one, work)):
                results.append(r)
                if progress:
                    progress(i + 1, len(work))
    else:
        for i, wk in enumerate(work):
            results.append(_one(wk))
            if progress:
                progress(i + 1, len(work))
    rows = []
    for s, r in zip(trials, results, strict=True):
        row = trial_factors(s, f"{s.trial_id}.mcap")
        row.update(r)
        if transport:
            row["transport"] = transport
        rows.append(row)
    index = {"suite": suite["name"], "seed": int(seed), "description": suite.get("description", ""),
             "synth_config": cfg_over, "trials": rows}
    path = out / "suite.json"
    _atomic_json(path, index)
    return path


def load_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (``dodgelab/schemas/scenario.schema.json``)."""
    from dodgelab.config import read_toml

    p = Path(path)
    data = read_toml(p, "scenario file")
    _validate(data, "scenario.schema.json", f"scenario file {p}")
    data = dict(data)
    data.pop("synth_config", None)
    data.setdefault("trial_id", p.stem)
    data.setdefault("suite", "scenario")
    return Scenario.from_dict(data, where=f"scenario file {p}")


def synth_scenario(path: str | Path, out_dir: str | Path) -> Path:
    """Synthesise the scenario TOML ``path`` into ``out_dir/<trial_id>.mcap``; return its path."""
    from dodgelab.synth.record import synth_trial

    scn = load_scenario_file(path)
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    cfg = synth_config({"name": scn.trial_id, "synth_config": data.get("synth_config", {})})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dst = out / f"{scn.trial_id}.mcap"
    synth_trial(scn, dst, cfg=cfg)
    return dst
