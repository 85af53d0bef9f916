"""The embedded store that makes codecs one at a time decodes and encodes exactly as a
plain rosbags store with the same types, on every message of the sample logs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from dodgelab.log.typestore import LazyCodecTypestore, embedded_typestore, parse_embedded

ROOT = Path(__file__).resolve().parents[1]
LOGS = sorted((ROOT / "sample_logs").rglob("*.mcap"))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    if hasattr(a, "__dataclass_fields__"):
        return type(a).__name__ == type(b).__name__ and all(
            _same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("log", LOGS, ids=lambda p: p.name)
def test_lazy_store_decodes_and_encodes_like_rosbags(log: Path) -> None:
    with log.open("rb") as f:
        reader = make_reader(f)
        schemas = {s.id: (s.name, s.data.decode()) for s in
                   reader.get_summary().schemas.values()}
        msgs = [(schemas[s.id][0], m.data) for s, _c, m in reader.iter_messages()]
    types: dict = {}
    for name, text in schemas.values():
        types.update(parse_embedded(name, text))
    plain = get_typestore(Stores.EMPTY)
    plain.register(types)
    lazy = embedded_typestore(tuple(schemas.values()))
    assert isinstance(lazy, LazyCodecTypestore)
    seen = set()
    for name, data in msgs:
        ty = name if name.count("/") == 2 else name.replace("/", "/msg/")
        a, b = lazy.deserialize_cdr(data, ty), plain.deserialize_cdr(data, ty)
        assert _same(a, b), ty
        if ty not in seen:  # encoding too, once per type (both byte orders)
            seen.add(ty)
            for le in (True, False):
                assert bytes(lazy.serialize_cdr(a, ty, little_endian=le)) == bytes(
                    plain.serialize_cdr(b, ty, little_endian=le)), ty
            assert bytes(lazy.serialize_ros1(a, ty)) == bytes(plain.serialize_ros1(b, ty))
            assert bytes(lazy.cdr_to_ros1(data, ty)) == bytes(plain.cdr_to_ros1(data, ty))
    assert len(seen) >= 5
    # only what was used got made: a type never serialised has no ROS 1 codec
    md = lazy.get_msgdef("builtin_interfaces/msg/Time")
    assert "deserialize_cdr_le" in vars(md)


def test_lazy_msgdef_has_every_msgdef_field() -> None:
    from dataclasses import fields

    from rosbags.interfaces import Msgdef

    ts = LazyCodecTypestore()
    ts.register(parse_embedded("std_msgs/msg/Header",
                               "builtin_interfaces/Time stamp\nstring frame_id\n"
                               + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\n"
                               "uint32 nanosec\n"))
    ref = get_typestore(Stores.ROS2_HUMBLE).get_msgdef("std_msgs/msg/Header")
    md = ts.get_msgdef("std_msgs/msg/Header")
    for f in fields(Msgdef):
        got, want = getattr(md, f.name), getattr(ref, f.name)
        if f.name in ("size_cdr", "size_ros1", "name", "fields"):
            assert got == want, f.name
        elif f.name != "cls":
            assert callable(got), f.name
    with pytest.raises(AttributeError):
        _ = md.no_such_codec
