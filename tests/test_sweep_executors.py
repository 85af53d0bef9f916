"""The same sweep on the local process pool and on Dask gives the same set of result lines."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sweepfake import fake_runner, worker_settings

from dodgelab.errors import UsageError
from dodgelab.runner import dask_available
from dodgelab.sweep import run_sweep

SMOKE = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke"
SMOKE_LOGS = sorted(SMOKE.glob("*.mcap"))
needs_dask = pytest.mark.skipif(not dask_available(), reason="dask[distributed] not installed")
needs_smoke = pytest.mark.skipif(not SMOKE_LOGS, reason="sample_logs/smoke/*.mcap not present")


def fake_logs(tmp_path: Path, n: int) -> list[Path]:
    d = tmp_path / "logs"
    d.mkdir()
    for i in range(n):
        (d / f"t{i:02d}.mcap").write_bytes(b"")
    return sorted(d.glob("*.mcap"))


def line_set(path: Path) -> set[bytes]:
    raw = path.read_bytes()
    out = raw.splitlines()
    assert len(out) == len(set(out)), "duplicate lines"
    return set(out)


@needs_dask
def test_local_and_dask_give_the_same_lines(tmp_path):
    logs = fake_logs(tmp_path, 3)
    grid = ["uad.alpha=0.5,1", "planning.w_d=10,20"]
    seen = []
    a = run_sweep(logs, grid, ["uad", "uad-nospatial"], tmp_path / "local",
                  executor="local", jobs=2, runner=fake_runner)
    b = run_sweep(logs, grid, ["uad", "uad-nospatial"], tmp_path / "dask", executor="dask",
                  jobs=2, runner=fake_runner, progress=lambda d, t: seen.append((d, t)))
    assert a.total == b.total == 3 * 2 * 2 * 2 == a.ran == b.ran
    la, lb = line_set(a.path), line_set(b.path)
    assert la == lb and len(la) == 24
    assert seen[0] == (0, 24) and seen[-1] == (24, 24)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)
    keys = {json.loads(x)["key"] for x in la}
    assert len(keys) == 24


@needs_dask
def test_the_local_dask_cluster_runs_without_malloc_trim_profiler_or_fast_tick():
    # the nanny's default MALLOC_TRIM_THRESHOLD_ makes glibc map and fault in every large
    # numpy temporary anew (~40 % more CPU per replay); the profiler samples every 10 ms
    import dask

    from dodgelab.runner import iter_dask

    assert dask.config.get("distributed.nanny.pre-spawn-environ").get(
        "MALLOC_TRIM_THRESHOLD_") is not None  # the default this guards against
    got = [r for _i, r in iter_dask(worker_settings, [0, 1], 1)]
    assert got == [{"trim": None, "profile": False, "tick": "1s", "blas": "1"}] * 2


def test_executor_option_errors(tmp_path):
    logs = fake_logs(tmp_path, 1)
    with pytest.raises(UsageError, match="executor"):
        run_sweep(logs, [], ["uad"], tmp_path / "x", executor="slurm", runner=fake_runner)
    with pytest.raises(UsageError, match="scheduler"):
        run_sweep(logs, [], ["uad"], tmp_path / "x", executor="local",
                  scheduler="tcp://127.0.0.1:1", runner=fake_runner)


@needs_dask
def test_unreachable_scheduler_is_one_clear_error(tmp_path):
    import dask

    logs = fake_logs(tmp_path, 1)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(UsageError, match="Dask scheduler"):
        run_sweep(logs, [], ["uad"], tmp_path / "x", executor="dask",
                  scheduler="tcp://127.0.0.1:9", runner=fake_runner)


@needs_smoke
def test_real_replay_path(tmp_path):
    from dodgelab.sim.batch import validate_result

    r = run_sweep(SMOKE_LOGS[:1], ["uad.alpha=1"], ["uad"], tmp_path / "sw", jobs=1)
    assert (r.total, r.ran, r.failed) == (1, 1, 0)
    (line,) = (tmp_path / "sw" / "results.jsonl").read_text().splitlines()
    res = json.loads(line)
    assert res["params"] == {"threat.alpha": 1.0} and len(res["key"]) == 16
    assert res["error"] is None and res["d_min_m"] is not None
    validate_result({k: v for k, v in res.items() if k not in ("params", "key")})


@pytest.mark.slow
@needs_smoke
@needs_dask
def test_real_replays_local_vs_dask(tmp_path):
    grid = ["threat.alpha=0.5,1"]
    a = run_sweep(SMOKE_LOGS[:1], grid, ["uad"], tmp_path / "l", executor="local", jobs=2)
    b = run_sweep(SMOKE_LOGS[:1], grid, ["uad"], tmp_path / "d", executor="dask", jobs=2)
    assert a.failed == b.failed == 0
    assert line_set(a.path) == line_set(b.path)


def test_a_trial_that_raises_becomes_an_unscored_result_in_every_runner(tmp_path):
    """batch, report and sweep share one guard: user errors keep their type, bugs are
    'internal error', both unscored with the trial's identity; the rest go through."""
    from dodgelab.runner import TrialTask, run_task
    from dodgelab.sim.batch import guarded

    def bad_input():
        raise UsageError("no such thing")

    def bug():
        raise ZeroDivisionError("oops")

    r = guarded(bad_input, "t1", "t1.mcap", "papt-uad", "uad", "0" * 16, {"a": 1}, 7)
    assert r["error"] == "UsageError: no such thing" and r["success"] is None
    assert (r["trial"], r["seed"], r["factors"]) == ("t1", 7, {"a": 1})
    r = guarded(bug, "t1", "t1.mcap", "papt-uad", "uad", "0" * 16, {})
    assert r["error"] == "internal error ZeroDivisionError: oops"
    assert guarded(lambda: {"ok": 1}, "t", "l", "s", "p", "h", {}) == {"ok": 1}
    missing = str(tmp_path / "gone.mcap")
    res = run_task(TrialTask("k", missing, "gone", "uad", {"threat.beta": 1.0}, {}, 3, {},
                             keyed=True))
    assert res["error"].startswith("InputNotFoundError") and res["key"] == "k"
    res = run_task(TrialTask("k", missing, "gone", "uad", out_dir=str(tmp_path / "run")))
    assert res["error"].startswith("InputNotFoundError") and res["success"] is None
    assert not (tmp_path / "run").exists()
