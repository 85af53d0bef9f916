"""A yes/no JSON Schema check for the keyword subset dodgelab's result schema uses.

Validating ``result.json`` through ``jsonschema`` costs ~0.06 s per process (its import,
the metaschema check, building the validator): a third of what a smoke replay spends
after its replay. :func:`compile_check` turns a schema that uses only ``type``,
``properties``, ``required``, ``additionalProperties``, ``items``, ``enum``, ``const``,
``minimum`` and ``pattern`` (plus the annotations ``$schema``, ``$id``, ``title``,
``description``) into a function that answers "valid?" with draft 2020-12's semantics;
a schema with any other keyword raises :class:`UnsupportedSchemaError`, and the caller keeps to
``jsonschema``. Only the answer comes from here: whoever gets ``False`` asks
``jsonschema`` for the error message, so messages stay ``jsonschema``'s own.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

Check = Callable[[Any], bool]

_ANNOTATIONS = frozenset({"$schema", "$id", "title", "description"})


class UnsupportedSchemaError(ValueError):
    """The schema uses a keyword :func:`compile_check` does not implement."""


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_type(x: Any, name: str) -> bool:
    """Draft 2020-12 ``type`` as jsonschema's default type checker reads Python values."""
    if name == "object":
        return isinstance(x, dict)
    if name == "array":
        return isinstance(x, list)
    if name == "string":
        return isinstance(x, str)
    if name == "number":
        return _is_number(x)
    if name == "integer":  # an integral float (1.0) is an integer in JSON Schema
        return _is_number(x) and (isinstance(x, int) or float(x).is_integer())
    if name == "boolean":
        return isinstance(x, bool)
    if name == "null":
        return x is None
    raise UnsupportedSchemaError(f"type {name!r}")


def json_equal(a: Any, b: Any) -> bool:
    """JSON equality as ``enum``/``const`` use it: booleans are not numbers, 1 == 1.0,
    arrays and objects element by element."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if _is_number(a) and _is_number(b):
        return bool(a == b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(json_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(json_equal(a[k], b[k]) for k in a)
    if type(a) is not type(b) and not (isinstance(a, str) and isinstance(b, str)):
        return False
    return bool(a == b)


def compile_check(schema: Any) -> Check:
    """A function ``instance -> bool``: does ``instance`` satisfy ``schema``?

    Raises :class:`UnsupportedSchemaError` for a keyword outside the subset above."""
    if schema is True:
        return lambda x: True
    if schema is False:
        return lambda x: False
    if not isinstance(schema, dict):
        raise UnsupportedSchemaError(f"schema {schema!r}")
    unknown = set(schema) - _ANNOTATIONS - {
        "type", "properties", "required", "additionalProperties", "items", "enum", "const",
        "minimum", "pattern"}
    if unknown:
        raise UnsupportedSchemaError(f"keywords {sorted(unknown)}")
    checks: list[Check] = []
    if "type" in schema:
        names = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        for n in names:
            _is_type(None, n)  # unknown type names refuse here, not at check time
        checks.append(lambda x, names=tuple(names): any(_is_type(x, n) for n in names))
    if "enum" in schema:
        options = list(schema["enum"])
        checks.append(lambda x: any(json_equal(x, o) for o in options))
    if "const" in schema:
        const = schema["const"]
        checks.append(lambda x: json_equal(x, const))
    if "minimum" in schema:
        low = schema["minimum"]
        checks.append(lambda x: not (_is_number(x) and x < low))
    if "pattern" in schema:
        rx = re.compile(schema["pattern"])
        checks.append(lambda x: not isinstance(x, str) or rx.search(x) is not None)
    if "required" in schema:
        req = tuple(schema["required"])
        checks.append(lambda x: not isinstance(x, dict) or all(k in x for k in req))
    props = {k: compile_check(v) for k, v in schema.get("properties", {}).items()}
    extra = (compile_check(schema["additionalProperties"])
             if "additionalProperties" in schema else None)
    if props or extra is not None:
        def check_members(x: Any) -> bool:
            if not isinstance(x, dict):
                return True
            for k, v in x.items():
                c = props.get(k, extra)
                if c is not None and not c(v):
                    return False
            return True
        checks.append(check_members)
    if "items" in schema:
        item = compile_check(schema["items"])
        checks.append(lambda x: not isinstance(x, list) or all(item(v) for v in x))
    return lambda x: all(c(x) for c in checks)
