"""The fast yes/no result check (dodgelab/metrics/jsoncheck.py) answers what jsonschema
answers, on real results and on every one-place mutation of them."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from dodgelab.metrics.jsoncheck import UnsupportedSchemaError, compile_check, json_equal
from dodgelab.sim.batch import RESULT_SCHEMA, failure_result, replay_to_dir, validate_result

SCHEMA = json.loads(RESULT_SCHEMA.read_text(encoding="utf-8"))
REF = jsonschema.Draft202012Validator(SCHEMA)
LOG = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"

#: Values every slot is replaced by: each JSON type, the integral float, the boundary of
#: ``minimum``, the pattern's and the enums' members and near misses, NaN.
POOL: list[Any] = [None, True, False, 0, 1, -1, 1.0, 2.5, -0.5, -1e-300, math.nan, "",
                   "x", "0123456789abcdef", "0123456789ABCDEF", "0123456789abcdef0",
                   "scored", "mocap", "model", "measured", "not_detected", "dodgelab.result/1",
                   [], [1], [{"t": 1.0, "released_within_s": None}], {}, {"a": 1},
                   {"available": True}, {"p50": 1.0}, {"p50": "x"}]


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    real = replay_to_dir(LOG, tmp_path_factory.mktemp("replay"), rerun=False)
    fail = failure_result("t", "t.mcap", "papt-uad", "uad", "0123456789abcdef", {}, "boom")
    return [json.loads(json.dumps(real)), fail]


def _slots(x: Any, path: tuple = ()) -> Iterator[tuple]:
    """Every path to a value inside ``x`` (dict keys and list indices)."""
    yield path
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _slots(v, (*path, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _slots(v, (*path, i))


def _mutations(doc: dict[str, Any]) -> Iterator[Any]:
    for path in _slots(doc):
        if not path:
            continue
        *head, last = path
        for v in POOL:
            m = copy.deepcopy(doc)
            parent = m
            for k in head:
                parent = parent[k]
            parent[last] = copy.deepcopy(v)
            yield m
        if isinstance(last, str):  # the key removed; and an unknown sibling key added
            m = copy.deepcopy(doc)
            parent = m
            for k in head:
                parent = parent[k]
            del parent[last]
            yield m
            parent["zz_unknown"] = 1.5
            yield m


def test_real_results_are_valid(results: list[dict[str, Any]]) -> None:
    check = compile_check(SCHEMA)
    for r in results:
        assert REF.is_valid(r) and check(r)
        validate_result(r)


def test_same_answer_as_jsonschema_on_every_mutation(results: list[dict[str, Any]]) -> None:
    check = compile_check(SCHEMA)
    n = {True: 0, False: 0}
    for r in results:
        for m in _mutations(r):
            want = REF.is_valid(m)
            assert check(m) == want, json.dumps(m)[:400]
            n[want] += 1
    # the corpus exercises both answers, many times
    assert n[True] > 500 and n[False] > 500, n


def test_whole_document_types() -> None:
    check = compile_check(SCHEMA)
    for doc in POOL:
        assert check(doc) == REF.is_valid(doc)


def test_invalid_result_message_is_jsonschemas(results: list[dict[str, Any]]) -> None:
    bad = {**results[1], "config_hash": "nothex"}
    with pytest.raises(jsonschema.ValidationError) as ref:
        jsonschema.validate(bad, SCHEMA)
    with pytest.raises(ValueError, match="does not match its schema") as got:
        validate_result(bad)
    assert str(got.value).endswith(ref.value.message)


def test_schema_itself_is_valid_draft_2020_12() -> None:
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


def test_unknown_keywords_refuse() -> None:
    for s in ({"maximum": 1}, {"properties": {"a": {"anyOf": []}}}, {"type": "decimal"},
              {"items": {"$ref": "#"}}):
        with pytest.raises(UnsupportedSchemaError):
            compile_check(s)


def test_json_equal_against_jsonschema_const() -> None:
    vals = [None, True, False, 0, 1, 1.0, 0.0, "1", [1], [1.0], [True], {"a": 1},
            {"a": 1.0}, {"a": True}, [], {}]
    for a in vals:
        for b in vals:
            want = jsonschema.Draft202012Validator({"const": b}).is_valid(a)
            assert json_equal(a, b) == want, (a, b)
