"""Find a keypoint source by name: built-ins, the ``dodgelab.keypoint_sources`` entry-point
group, or a ``package.module:Class`` string (``architecture.md``, "Plugins").

A plugin distribution declares, in its ``pyproject.toml``::

    [project.entry-points."dodgelab.keypoint_sources"]
    mypose = "mypkg.pose:MyPoseSource"

and ``get_keypoint_source("mypose", **options)`` then builds ``MyPoseSource(**options)``.
"""

from __future__ import annotations

import importlib
import inspect
from typing import TYPE_CHECKING, Any

from dodgelab.errors import UsageError
from dodgelab.perception.keypoints.base import KeypointSource, is_keypoint_source

if TYPE_CHECKING:
    import importlib.metadata

ENTRY_POINT_GROUP = "dodgelab.keypoint_sources"

#: Built-in sources: name -> ``module:Class`` (imported only when asked for).
BUILTINS: dict[str, str] = {
    "recorded": "dodgelab.perception.keypoints.recorded:RecordedKeypoints",
    "rtmpose": "dodgelab.perception.keypoints.rtmpose:RtmPoseSource",
}


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    import importlib.metadata

    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_keypoint_sources() -> dict[str, str]:
    """Every source findable by name: ``name -> module:Class`` (built-ins win over plugins)."""
    found = {name: ep.value for name, ep in _entry_points().items()}
    found.update(BUILTINS)
    return dict(sorted(found.items()))


def _import_target(target: str, what: str) -> Any:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise UsageError(f"keypoint source {what!r}: expected 'package.module:Class'")
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as e:  # ImportError, or a plugin module failing at import time
        raise UsageError(f"keypoint source {what!r}: cannot import module {module_name!r} "
                         f"({type(e).__name__}: {e})") from e
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError as e:
            raise UsageError(f"keypoint source {what!r}: module {module_name!r} has no "
                             f"attribute {attr!r}") from e
    return obj


def resolve_keypoint_source(name: str) -> Any:
    """The class (or factory) behind ``name``, without instantiating it."""
    if name in BUILTINS:
        return _import_target(BUILTINS[name], name)
    eps = _entry_points()
    if name in eps:
        try:
            return eps[name].load()
        except Exception as e:  # a broken plugin must not give a traceback
            raise UsageError(f"keypoint source {name!r}: entry point {eps[name].value!r} "
                             f"failed to load ({type(e).__name__}: {e})") from e
    if ":" in name:
        return _import_target(name, name)
    known = ", ".join(available_keypoint_sources())
    raise UsageError(f"unknown keypoint source {name!r}; known: {known} "
                     f"(or give 'package.module:Class')")


def get_keypoint_source(name: str, **options: Any) -> KeypointSource:
    """Build the keypoint source ``name`` with ``options`` (e.g. ``pose_model=...``).

    Raises :class:`UsageError` for an unknown name, an import failure, options the
    source does not take (or required ones missing), or an object that is not a
    keypoint source (needs ``name``, ``__call__(frame)`` and ``reset()``).
    """
    factory = resolve_keypoint_source(name)
    if not callable(factory):
        raise UsageError(f"keypoint source {name!r} is not a class or factory")
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        try:
            sig.bind(**options)
        except TypeError as e:
            takes = ", ".join(p for p in sig.parameters if p not in ("args", "kwargs")) or "none"
            raise UsageError(f"keypoint source {name!r}: {e} (options: {takes})") from e
    source = factory(**options)
    if not is_keypoint_source(source):
        raise UsageError(f"keypoint source {name!r} ({type(source).__name__}) is not a "
                         f"KeypointSource: it needs a str 'name', __call__(frame) and reset()")
    return source
