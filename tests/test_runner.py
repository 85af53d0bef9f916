"""The one runner: task groups share one perception pass and give the same bytes as
separate replays; local workers are warm (reused, one thread per BLAS pool)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from runnerfake import worker_facts

from dodgelab.config import Config
from dodgelab.runner import WORKER_ENV, TrialTask, group_tasks, iter_local, run_group

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sample_logs" / "smoke"
PLANNERS = ["uad", "uad-notemporal", "uad-nospatial", "hover"]


def _tasks(log: Path, out: Path | None, planners: list[str] = PLANNERS) -> list[TrialTask]:
    base = Config().to_dict()
    return [TrialTask(f"{log.stem}/{p}", str(log), log.stem, p, {}, {}, 0, base,
                      out_dir=None if out is None else str(out / p)) for p in planners]


def test_one_perception_pass_per_trial_gives_the_bytes_of_separate_replays(tmp_path: Path
                                                                           ) -> None:
    from dodgelab.metrics.result import build_result
    from dodgelab.sim.replay import PerceptionCache, run_replay

    log = SMOKE / "smoke-0001.mcap"
    # the engine level: the cache is used (three of four replays perceive nothing) ...
    cfg = Config()
    cache = PerceptionCache()
    shared = [build_result(run_replay(log, p, config=cfg, cache=cache), cfg, {})
              for p in PLANNERS]
    assert cache.hits == len(PLANNERS) - 1
    alone = [build_result(run_replay(log, p, config=cfg), cfg, {}) for p in PLANNERS]
    assert [json.dumps(r, sort_keys=True) for r in shared] == \
        [json.dumps(r, sort_keys=True) for r in alone]
    assert len({r["d_min_m"] for r in alone}) > 1  # the planners do differ on this trial
    # ... and the runner level, files included: a group against one task at a time
    grouped = run_group(_tasks(log, tmp_path / "g"), PerceptionCache())
    single = [run_group([t], PerceptionCache(max_entries=0))[0]
              for t in _tasks(log, tmp_path / "s")]
    assert grouped == single
    for p in PLANNERS:
        for name in ("result.json", "outputs.mcap"):
            assert (tmp_path / "g" / p / name).read_bytes() == \
                (tmp_path / "s" / p / name).read_bytes(), (p, name)


def test_a_grid_point_of_threat_or_planning_reuses_the_perception() -> None:
    """papt-uad perceives from the log, perception and sim sections only: replays that
    differ in threat or planning parameters share one pass, results unchanged; a
    perception parameter perceives anew."""
    from dodgelab.sim.replay import PerceptionCache

    log = SMOKE / "smoke-0000.mcap"
    base = Config().to_dict()
    tasks = [TrialTask(f"k{i}", str(log), log.stem, "uad", params, {}, 0, base, keyed=True)
             for i, params in enumerate([{"threat.alpha": 0.5}, {"threat.alpha": 2.0},
                                         {"planning.w_d": 3.0},
                                         {"perception.depth_window_px": 3}])]
    cache = PerceptionCache()
    shared = run_group(tasks, cache)
    assert cache.hits == 2  # the perception parameter was not served from the cache
    alone = [run_group([t], PerceptionCache(max_entries=0))[0] for t in tasks]
    assert shared == alone
    assert len({r["d_min_m"] for r in alone[:2]}) == 2  # alpha does change the dodge


def test_the_cache_keeps_at_most_its_bound() -> None:
    from dodgelab.sim.replay import PerceptionCache

    c = PerceptionCache(max_entries=2)
    for k in "abc":
        c.put(k, k)  # type: ignore[arg-type]
    assert (c.get("a"), c.get("b"), c.get("c"), c.hits) == (None, "b", "c", 2)
    z = PerceptionCache(max_entries=0)
    z.put("a", "a")  # type: ignore[arg-type]
    assert z.get("a") is None


def test_groups_are_one_trial_and_config_of_a_sharing_system() -> None:
    a, b = SMOKE / "smoke-0000.mcap", SMOKE / "smoke-0001.mcap"
    tasks = _tasks(a, None, ["uad", "hover"]) + _tasks(b, None, ["uad"]) + \
        _tasks(a, None, ["uad-nospatial"])
    other = TrialTask("x", str(a), a.stem, "uad", {"threat.alpha": 2.0}, {}, 0,
                      Config().to_dict())
    lu = [TrialTask(f"lu{i}", str(a), a.stem, None, system="lu2022") for i in range(2)]
    groups = group_tasks([*tasks, other, *lu])
    assert [[t.key for t in g] for g in groups] == [
        ["smoke-0000/uad", "smoke-0000/hover", "smoke-0000/uad-nospatial"],
        ["smoke-0001/uad"], ["x"], ["lu0"], ["lu1"]]  # lu2022 perceives per replay


def test_local_workers_stay_warm_with_one_thread_each() -> None:
    before = {k: os.environ.get(k) for k in WORKER_ENV}
    got = dict(iter_local(worker_facts, list(range(8)), jobs=2))
    assert sorted(got) == list(range(8))
    pids = {g["pid"] for g in got.values()}
    # two processes took all eight: this one (the first item, and more while the worker
    # started) and one worker (forked on Linux, spawned elsewhere)
    assert len(pids) == 2 and os.getpid() in pids and got[0]["pid"] == os.getpid()
    workers = [g for g in got.values() if g["pid"] != os.getpid()]
    assert len({g["pid"] for g in workers}) == 1
    assert all(g["env"] == WORKER_ENV for g in workers)
    assert all(g["warm"] for g in workers)  # the stack is imported (initializer or fork)
    assert {k: os.environ.get(k) for k in WORKER_ENV} == before  # the parent is unchanged


def test_dask_workers_get_the_same_environment_and_warm_up() -> None:
    import pytest

    from dodgelab.runner import dask_available, iter_dask

    if not dask_available():
        pytest.skip("dask[distributed] not installed")
    got = dict(iter_dask(worker_facts, [0, 1, 2], jobs=1))
    assert sorted(got) == [0, 1, 2]
    assert all(g["env"] == WORKER_ENV and g["warm"] for g in got.values())


def test_replaying_processes_tune_glibc_malloc() -> None:
    import ctypes
    import sys

    import pytest

    from dodgelab.runner import tune_malloc

    if not sys.platform.startswith("linux"):
        assert tune_malloc() is False
        return
    try:
        ctypes.CDLL("libc.so.6").mallopt  # noqa: B018
    except (OSError, AttributeError):
        pytest.skip("no glibc")
    assert tune_malloc() is True  # mallopt accepted both settings
