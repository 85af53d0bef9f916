"""Planners by name: built-ins, the ``dodgelab.planners`` entry-point group, or
``package.module:Class`` strings.

A planner follows :class:`~dodgelab.planning.protocol.Planner`: ``name``,
``threat_kind``, ``reset()``, ``plan(t, uav_state, threats, goal) -> Trajectory | None``
(``None`` keeps the current plan) and ``report() -> PlannerReport``. A plugin is a class
(or factory) called as ``Cls.from_config(config)`` when it has that classmethod, else
``Cls(config)``, with the whole :class:`~dodgelab.config.Config`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

from dodgelab.config import Config
from dodgelab.errors import UsageError
from dodgelab.planning.protocol import Planner, PlannerReport
from dodgelab.planning.trajectory import Trajectory
from dodgelab.planning.uad import UadNoSpatialPlanner, UadNoTemporalPlanner, UadPlanner
from dodgelab.types import ReleaseCandidate, UavState

ENTRY_POINT_GROUP = "dodgelab.planners"


class UnknownPlannerError(UsageError):
    """No planner of that name (built-in, entry point or module:Class)."""


class HoverPlanner:
    """``hover`` — never dodges: always returns ``None``, so the UAV keeps its recorded
    path (or hovers). The floor every success-rate report is compared with."""

    name = "hover"
    threat_kind = "any"

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or Config()

    def reset(self) -> None:
        """Nothing to forget."""

    def report(self) -> PlannerReport:
        """It never solves: no compute beyond the fixed replan cost."""
        return PlannerReport(0, 0, 0.0)

    def plan(self, t: float, uav_state: UavState, threats: list[ReleaseCandidate],
             goal: np.ndarray) -> Trajectory | None:
        """Always ``None``."""
        return None


BUILTIN: dict[str, Any] = {
    "uad": UadPlanner,
    "uad-notemporal": UadNoTemporalPlanner,
    "uad-nospatial": UadNoSpatialPlanner,
    "hover": HoverPlanner,
    "lu2022": "dodgelab.planning.lu2022:Lu2022Planner",  # imported on first use
}


def import_object(path: str, what: str, error: type[UsageError] = UsageError) -> Any:
    """The object a ``package.module:Attr.attr`` string names (``error`` when it cannot be
    imported: one line naming ``what``)."""
    mod, _, attr = path.partition(":")
    try:
        obj: Any = importlib.import_module(mod)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise error(f"{what}: cannot import it ({exc}); check the module:Class path"
                    ) from None
    return obj


def _entry_points() -> dict[str, Callable[[], Any]]:
    """name -> loader of the installed ``dodgelab.planners`` entry points."""
    from importlib.metadata import entry_points

    return {ep.name: ep.load for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available() -> list[str]:
    """Names of the built-in and installed planners."""
    return sorted(set(BUILTIN) | set(_entry_points()))


def _load(name: str) -> Any:
    if name in BUILTIN:
        obj = BUILTIN[name]
        return _load(obj) if isinstance(obj, str) else obj
    eps = _entry_points()
    if name in eps:
        return eps[name]()
    if ":" in name:
        return import_object(name, f"planner {name!r}", UnknownPlannerError)
    raise UnknownPlannerError(
        f"unknown planner {name!r}; choose one of {', '.join(available())} "
        "or give package.module:Class")


def get_planner(name: str, config: Config | None = None) -> Planner:
    """Build the planner ``name`` with ``config`` (defaults if None)."""
    cls = _load(name)
    config = config or Config()
    make = getattr(cls, "from_config", None)
    return make(config) if callable(make) else cls(config)


def planner_threats(name: str, cls: Any | None = None) -> str:
    """The threats planner ``name`` takes: its class's ``threat_kind`` (``"any"`` for a
    planner that ignores them), else ``"release_candidates"`` (a plug-in that says
    nothing is taken to plan against PAPT's candidates, as the paper's planner does)."""
    obj = cls if cls is not None else _load(name)
    return str(getattr(obj, "threat_kind", None) or "release_candidates")


__all__ = ["BUILTIN", "ENTRY_POINT_GROUP", "HoverPlanner", "Planner", "PlannerReport",
           "UnknownPlannerError", "available", "get_planner", "load_planner",
           "planner_threats"]


def load_planner(name: str) -> Any:
    """The class (or factory) registered as ``name``, not yet built."""
    return _load(name)
