"""The planner's static-obstacle map (J_o) for one trial: from the trial metadata or a file.

A synthetic recording carries its scene's boxes as ``planner_map`` in the
``dodgelab.scenario`` metadata record (``planning.obstacles`` entries, see
:func:`dodgelab.synth.world.planner_map`); a real recording has none, so its map comes
from a user's file (TOML or JSON with an ``obstacles`` array of the same entries).

Precedence (:func:`config_with_map`): a map file given by the user, else obstacles set
in the configuration (``planning.obstacles`` non-empty), else the trial metadata, else
no obstacles. Pure: the caller reads the metadata and passes it in.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dodgelab.config import Config, read_toml
from dodgelab.errors import ConfigError

MAP_SOURCES = ("file", "config", "metadata", "none")


def map_from_metadata(scenario: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The ``planner_map`` entries of a trial's scenario metadata ([] when there is none)."""
    if not isinstance(scenario, Mapping):
        return []
    items = scenario.get("planner_map")
    if not items:
        return []
    if not isinstance(items, list) or not all(isinstance(it, Mapping) for it in items):
        raise ConfigError("trial metadata planner_map is not a list of obstacle tables")
    _check(items, "trial metadata planner_map")
    return [dict(it) for it in items]


def load_map_file(path: str | Path) -> list[dict[str, Any]]:
    """A user's map file: TOML or JSON with ``obstacles = [{type="box", lo, hi}, ...]``."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        if not p.is_file():
            raise ConfigError(f"map file {p} not found; pass an existing TOML or JSON file")
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"map file {p} is not valid JSON: {exc}") from None
    else:
        doc = read_toml(p, "map file")
    items = doc.get("obstacles") if isinstance(doc, dict) else None
    if not isinstance(items, list) or not all(isinstance(it, dict) for it in items):
        raise ConfigError(f"map file {p}: expected an 'obstacles' array of tables "
                          "({type=\"box\", lo=[..], hi=[..]} or {type=\"sphere\", center, radius})")
    _check(items, f"map file {p}")
    return [dict(it) for it in items]


def config_with_map(cfg: Config, scenario: Mapping[str, Any] | None = None,
                    map_file: str | Path | None = None) -> tuple[Config, str]:
    """``cfg`` with ``planning.obstacles`` set by the precedence in the module doc.

    Returns ``(config, source)``, source one of :data:`MAP_SOURCES`. ``cfg`` itself is not
    modified.
    """
    if map_file is not None:
        items, src = load_map_file(map_file), "file"
    elif cfg.planning.obstacles:
        return cfg, "config"
    else:
        items = map_from_metadata(scenario)
        src = "metadata" if items else "none"
    if not items:
        return cfg, src
    planning = dataclasses.replace(cfg.planning, obstacles=items)
    return dataclasses.replace(cfg, planning=planning), src


def _check(items: list, what: str) -> None:
    from dodgelab.planning.uad import obstacles_from_config  # the planner's own parser

    try:
        obstacles_from_config(items)
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None
