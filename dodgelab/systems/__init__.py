"""Dodging systems by name: built-ins, the ``dodgelab.systems`` entry-point group, or
``package.module:Class`` strings — registered like planners.

A system follows :class:`~dodgelab.systems.base.System`. Adding one is one file (the
class) plus an entry point in its package's ``pyproject.toml``::

    [project.entry-points."dodgelab.systems"]
    mysystem = "mypkg.mysystem:MySystem"
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from dodgelab.config import Config
from dodgelab.errors import UsageError

ENTRY_POINT_GROUP = "dodgelab.systems"

BUILTIN: dict[str, str] = {
    "papt-uad": "dodgelab.systems.papt_uad:PaptUadSystem",
    "lu2022": "dodgelab.systems.lu2022:Lu2022System",
}


def _entry_points() -> dict[str, Callable[[], Any]]:
    """name -> loader of the installed ``dodgelab.systems`` entry points."""
    from importlib.metadata import entry_points

    return {ep.name: ep.load for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_systems() -> list[str]:
    """Names of the built-in and installed systems."""
    return sorted(set(BUILTIN) | set(_entry_points()))


def _import(path: str, what: str) -> Any:
    from dodgelab.planning.registry import import_object

    return import_object(path, what)


def load_system(name: str) -> Any:
    """The system class registered as ``name`` (not yet built)."""
    if name in BUILTIN:
        return _import(BUILTIN[name], f"system {name!r}")
    eps = _entry_points()
    if name in eps:
        return eps[name]()
    if ":" in name:
        return _import(name, f"system {name!r}")
    raise UsageError(f"--system {name!r}: choose one of {', '.join(available_systems())} "
                     "or give package.module:Class")


def default_planner(system: str) -> str:
    """The planner ``system`` drives when none is given."""
    return str(load_system(system).default_planner)


def check_planner(planner: str | None, system: str, config: Config | None = None) -> None:
    """Raise a UsageError unless ``system`` is known, ``planner`` (default: the system's
    own) can be built, and the system can drive it (what it hands over is what the
    planner takes): commands call it before writing anything."""
    from dodgelab.planning.registry import get_planner, load_planner

    cls = load_system(system)
    name = planner or cls.default_planner
    check_combination(name, system, load_planner(name))
    get_planner(name, config)


def check_combination(planner: str, system: str, planner_cls: Any | None = None) -> None:
    """UsageError when ``system`` cannot drive ``planner`` (e.g. ``--system lu2022
    --planner uad``: ball tracks handed to a planner of release candidates)."""
    from dodgelab.planning.registry import planner_threats

    want = planner_threats(planner, planner_cls)
    sys_cls = load_system(system)
    have = getattr(sys_cls, "threat_kind", None)
    if want == "any" or have is None or want == have:
        return
    other = [s for s in available_systems()
             if getattr(_safe_load(s), "threat_kind", None) == want]
    raise UsageError(f"planner {planner!r} takes {want.replace('_', ' ')} but system "
                     f"{system!r} hands its planner {have.replace('_', ' ')}; use "
                     + (f"--system {other[0]}" if other else "another planner")
                     + f" or --planner {sys_cls.default_planner}")


def _safe_load(name: str) -> Any:
    try:
        return load_system(name)
    except UsageError:
        return None


def build_system(name: str, config: Config, planner: Any, keypoints: str = "recorded",
                 keypoint_options: dict[str, Any] | None = None) -> Any:
    """Build system ``name`` for one replay with its planner object."""
    return load_system(name)(config, planner, keypoints=keypoints,
                             keypoint_options=keypoint_options)
