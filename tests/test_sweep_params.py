"""Sweep parameters: parsing, the uad.* alias, validation, keys, the task grid."""

from __future__ import annotations

from pathlib import Path

import pytest

from dodgelab.config import Config
from dodgelab.errors import ConfigError, UsageError
from dodgelab.sim.batch import TrialSpec
from dodgelab.sweep import (
    build_tasks,
    nest,
    parse_param,
    resolve_name,
    resolve_sets,
    task_key,
)


def test_parse_values_and_alias():
    assert parse_param("uad.alpha=0.5,1,2") == ("uad.alpha", "threat.alpha", [0.5, 1.0, 2.0])
    assert parse_param("uad.w_d=10, 20")[1:] == ("planning.w_d", [10.0, 20.0])
    assert parse_param("perception.theta_a=3")[1:] == ("perception.theta_a", [3.0])
    assert parse_param("planning.pieces=4,5")[2] == [4, 5]
    assert resolve_name("threat.beta") == "threat.beta"


@pytest.mark.parametrize("bad", ["uad.nope=1", "threat.alpha=abc", "planning.pieces=1.5",
                                 "nosection.x=1"])
def test_bad_values_are_config_errors(bad):
    with pytest.raises(ConfigError):
        parse_param(bad)


@pytest.mark.parametrize("bad", ["threat.alpha", "threat.alpha=", "threat.alpha=1,1"])
def test_bad_syntax_is_a_usage_error(bad):
    with pytest.raises(UsageError):
        parse_param(bad)


def test_sets_alias_and_nest():
    assert resolve_sets(["uad.alpha=0.7"]) == ["threat.alpha=0.7"]
    assert nest({"threat.alpha": 1.0, "planning.w_d": 2.0}) == {
        "threat": {"alpha": 1.0}, "planning": {"w_d": 2.0}}


def test_key_is_stable_and_order_independent():
    k = task_key("t1", "uad", {"threat.alpha": 1.0, "planning.w_d": 2.0}, 0)
    assert k == task_key("t1", "uad", {"planning.w_d": 2.0, "threat.alpha": 1.0}, 0)
    assert k != task_key("t1", "uad", {"threat.alpha": 1.0, "planning.w_d": 2.0}, 1)
    assert k != task_key("t2", "uad", {"threat.alpha": 1.0, "planning.w_d": 2.0}, 0)
    assert len(k) == 16 and int(k, 16) >= 0


def test_grid_is_the_cross_product(tmp_path):
    specs = [TrialSpec(f"t{i}", tmp_path / f"t{i}.mcap", {"distance_m": 3.0}) for i in range(3)]
    grid = {"threat.alpha": [0.5, 1.0], "planning.w_d": [10.0, 20.0, 30.0]}
    tasks = build_tasks(specs, grid, ["uad", "uad-nospatial"], Config())
    assert len(tasks) == 2 * 3 * 2 * 3
    assert len({t.key for t in tasks}) == len(tasks)
    assert all(Path(t.log).is_absolute() for t in tasks)
    assert tasks[0].params == {"threat.alpha": 0.5, "planning.w_d": 10.0}
    assert tasks[0].factors == {"distance_m": 3.0}
    no_params = build_tasks(specs, {}, ["uad"], Config())
    assert [t.params for t in no_params] == [{}, {}, {}]
