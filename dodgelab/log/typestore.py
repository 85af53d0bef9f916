"""ROS message type stores: the stock Humble/Jazzy store plus dodgelab_msgs (``schemas/msg``)."""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.store import Typestore

from dodgelab.errors import ConfigError

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "schemas"
MSG_DIR = SCHEMA_DIR / "msg"
DODGELAB_PKG = "dodgelab_msgs"

_STORES = {
    "ros2_humble": Stores.ROS2_HUMBLE,
    "ros2_jazzy": Stores.ROS2_JAZZY,
    "ros1_noetic": Stores.ROS1_NOETIC,
}


def dodgelab_msg_texts() -> dict[str, str]:
    """``{"dodgelab_msgs/msg/Name": definition}`` read from ``dodgelab/schemas/msg/*.msg``."""
    out = {}
    for f in sorted(MSG_DIR.glob("*.msg")):
        text = f.read_text(encoding="utf-8")
        # Inside a package, bare type names refer to the same package.
        text = re.sub(r"^(\s*)([A-Z]\w*)(\[\])?(\s+\w+)", rf"\1{DODGELAB_PKG}/\2\3\4",
                      text, flags=re.M)
        out[f"{DODGELAB_PKG}/msg/{f.stem}"] = text
    return out


def check_store_name(name: str) -> None:
    """Raise :class:`ConfigError` unless ``name`` is a stock store :func:`base_typestore` knows."""
    if name not in _STORES:
        raise ConfigError(f"log.typestore {name!r} unknown; use one of {', '.join(_STORES)}")


@functools.lru_cache(maxsize=4)
def base_typestore(name: str = "ros2_humble") -> Typestore:
    """The stock store ``name`` with dodgelab_msgs registered (cached; do not mutate)."""
    check_store_name(name)
    ts = get_typestore(_STORES[name])
    types: dict = {}
    for msgtype, text in dodgelab_msg_texts().items():
        types.update(get_types_from_msg(text, msgtype))
    ts.register(types)
    return ts


def msgdef(ts: Typestore, msgtype: str) -> str:
    """The full ``ros2msg`` definition text (with dependencies) of ``msgtype``."""
    return ts.generate_msgdef(msgtype, ros_version=2)[0]


_SEP = re.compile(r"^={10,}\s*\nMSG: (\S+)\s*\n", re.M)


def parse_embedded(schema_name: str, text: str) -> dict:
    """Parse an MCAP ``ros2msg`` schema (a definition followed by ``MSG:`` sections)."""
    parts = _SEP.split(text)
    types: dict = {}
    types.update(get_types_from_msg(parts[0], norm_type_name(schema_name)))
    for i in range(1, len(parts), 2):
        types.update(get_types_from_msg(parts[i + 1], norm_type_name(parts[i])))
    return types


@functools.lru_cache(maxsize=8)
def embedded_typestore(schemas: tuple[tuple[str, str], ...]) -> Typestore | None:
    """A store holding the types of ``(schema_name, ros2msg_text)`` pairs (cached; do not mutate).

    Bags of one rig embed the same definitions, so the store (and the deserialisers
    rosbags compiles into it) is built once per process, not once per bag. Schemas that
    do not parse are left out (their types decode with the stock store); None when
    nothing parses.
    """
    types: dict = {}
    for name, text in schemas:
        if not text.strip():
            continue
        try:
            types.update(parse_embedded(name, text))
        except Exception:  # noqa: BLE001 - an unparsable embedded schema -> fallback store
            continue
    if not types:
        return None
    ts = LazyCodecTypestore()
    try:
        ts.register(types)
    except Exception:  # noqa: BLE001 - inconsistent definitions -> fallback store
        return None
    return ts


class _LazyMsgdef:
    """A rosbags ``Msgdef`` whose codecs are generated at first use, each by rosbags' own
    generator (so each is the function rosbags would make), instead of all thirteen
    (CDR and ROS 1, both byte orders, sizes, conversions) at the type's first message."""

    def __init__(self, ts: Typestore, typename: str) -> None:
        self.name = typename
        self.fields = [(normalize_fieldname(n), desc) for n, desc in ts.fielddefs[typename][1]]
        self.cls = ts.types[typename]
        self._ts = ts

    def __getattr__(self, attr: str) -> Any:  # only for codecs not made yet
        if attr.startswith("_") or attr not in _codec_makers():
            raise AttributeError(attr)
        made = _codec_makers()[attr](self.fields, self._ts, self.name)
        for k, v in made.items():
            setattr(self, k, v)
        return made[attr]


@functools.cache
def _codec_makers() -> dict[str, Any]:
    """Msgdef attribute -> a function ``(fields, store, typename) -> {attr: value}``."""
    from rosbags.serde import cdr, ros1

    def getsize_cdr(f: Any, ts: Any, _n: str) -> dict[str, Any]:
        fn, size = cdr.generate_getsize_cdr(f, ts)
        return {"getsize_cdr": fn, "size_cdr": size}

    def getsize_ros1(f: Any, ts: Any, _n: str) -> dict[str, Any]:
        fn, size = ros1.generate_getsize_ros1(f, ts)
        return {"getsize_ros1": fn, "size_ros1": size}

    def one(attr: str, make: Any) -> Any:
        return lambda f, ts, n: {attr: make(f, ts, n)}

    return {
        "getsize_cdr": getsize_cdr, "size_cdr": getsize_cdr,
        "getsize_ros1": getsize_ros1, "size_ros1": getsize_ros1,
        "serialize_cdr_le": one("serialize_cdr_le",
                                lambda f, ts, n: cdr.generate_serialize_cdr(f, ts, "le")),
        "serialize_cdr_be": one("serialize_cdr_be",
                                lambda f, ts, n: cdr.generate_serialize_cdr(f, ts, "be")),
        "deserialize_cdr_le": one("deserialize_cdr_le",
                                  lambda f, ts, n: cdr.generate_deserialize_cdr(f, ts, "le")),
        "deserialize_cdr_be": one("deserialize_cdr_be",
                                  lambda f, ts, n: cdr.generate_deserialize_cdr(f, ts, "be")),
        "serialize_ros1": one("serialize_ros1",
                              lambda f, ts, n: ros1.generate_serialize_ros1(f, ts)),
        "deserialize_ros1": one("deserialize_ros1",
                                lambda f, ts, n: ros1.generate_deserialize_ros1(f, ts)),
        "getsize_ros1_to_cdr": one("getsize_ros1_to_cdr", lambda f, ts, n: (
            ros1.generate_ros1_to_cdr(f, n, ts, copy=False))),
        "ros1_to_cdr": one("ros1_to_cdr", lambda f, ts, n: (
            ros1.generate_ros1_to_cdr(f, n, ts, copy=True))),
        "getsize_cdr_to_ros1": one("getsize_cdr_to_ros1", lambda f, ts, n: (
            ros1.generate_cdr_to_ros1(f, n, ts, copy=False))),
        "cdr_to_ros1": one("cdr_to_ros1", lambda f, ts, n: (
            ros1.generate_cdr_to_ros1(f, n, ts, copy=True))),
    }


class LazyCodecTypestore(Typestore):
    """A rosbags store whose message codecs are generated one by one at first use.

    rosbags makes all thirteen codecs of a type (and of every type it contains) at the
    type's first message; a replay only ever deserialises little-endian CDR, so here
    only that codec is made (~0.05 s less on a smoke trial's first pass). Each codec is
    made by the same rosbags generator from the same fields, so messages decode and
    encode exactly as with a plain store (test)."""

    def get_msgdef(self, typename: str) -> Any:
        md = self.cache.get(typename)
        if md is None:
            md = self.cache[typename] = _LazyMsgdef(self, typename)  # type: ignore[assignment]
        return md


def norm_type_name(name: str) -> str:
    """A ROS type name in ``pkg/msg/Name`` form (ROS 1 and short names are ``pkg/Name``)."""
    if name.count("/") == 1:
        pkg, n = name.split("/")
        return f"{pkg}/msg/{n}"
    return name
