"""Streaming and resuming: torn lines repaired, a killed sweep finishes only what is missing."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweepfake import fake_runner

from dodgelab.errors import ConfigError, UsageError
from dodgelab.sweep import run_sweep
from dodgelab.sweep.jsonl import ResultLog, repair_tail

TESTS = Path(__file__).resolve().parent


def fake_logs(tmp_path: Path, n: int = 4) -> list[Path]:
    """Empty files standing in for recordings (the fake runner never opens them)."""
    d = tmp_path / "logs"
    d.mkdir(exist_ok=True)
    out = []
    for i in range(n):
        p = d / f"trial-{i:02d}.mcap"
        p.write_bytes(b"")
        out.append(p)
    return out


def lines(path: Path) -> list[dict]:
    raw = path.read_bytes()
    assert raw.endswith(b"\n")
    return [json.loads(x) for x in raw.decode().splitlines()]


def test_repair_tail_truncates_to_the_last_newline(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_bytes(b'{"key": "a"}\n{"key": "b"}\n{"key": "c", "d_m')
    assert repair_tail(p) == len(b'{"key": "c", "d_m')
    assert p.read_bytes() == b'{"key": "a"}\n{"key": "b"}\n'
    assert repair_tail(p) == 0
    p.write_bytes(b'{"torn')
    repair_tail(p)
    assert p.read_bytes() == b""


def test_result_log_skips_done_keys_and_locks(tmp_path):
    p = tmp_path / "results.jsonl"
    with ResultLog(p) as log:
        assert log.append({"key": "a", "v": 1})
        assert not log.append({"key": "a", "v": 2})
        with pytest.raises(UsageError, match="another sweep"):
            ResultLog(p)
    with ResultLog(p) as log:
        assert log.keys == {"a"}
    p.write_text('{"key": "a"}\ngarbage\n{"key": "b"}\n')
    with pytest.raises(ConfigError, match=":2:"):
        ResultLog(p)


def test_torn_last_line_is_dropped_and_rerun(tmp_path):
    logs = fake_logs(tmp_path)
    out = tmp_path / "sw"
    r1 = run_sweep(logs, ["threat.alpha=0.5,1"], ["uad"], out, jobs=1, runner=fake_runner)
    assert (r1.total, r1.ran, r1.skipped) == (8, 8, 0)
    full = (out / "results.jsonl").read_bytes()
    # simulate a kill in the middle of writing the last line
    cut = full[: full.rstrip(b"\n").rfind(b"\n") + 1] + full.splitlines()[-1][:25]
    (out / "results.jsonl").write_bytes(cut)
    r2 = run_sweep(logs, ["threat.alpha=0.5,1"], ["uad"], out, jobs=1, runner=fake_runner)
    assert (r2.ran, r2.skipped) == (1, 7)
    got = lines(out / "results.jsonl")
    assert len(got) == 8 and len({g["key"] for g in got}) == 8
    assert sorted((out / "results.jsonl").read_bytes().splitlines()) == \
        sorted(full.splitlines())
    # a third run has nothing left to do
    r3 = run_sweep(logs, ["threat.alpha=0.5,1"], ["uad"], out, jobs=1, runner=fake_runner)
    assert (r3.ran, r3.skipped) == (0, 8)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["params"] == {"threat.alpha": [0.5, 1.0]} and len(meta["history"]) == 2


def test_grown_grid_runs_only_the_new_points(tmp_path):
    logs = fake_logs(tmp_path, 2)
    out = tmp_path / "sw"
    run_sweep(logs, ["uad.alpha=0.5"], ["uad"], out, jobs=1, runner=fake_runner)
    r = run_sweep(logs, ["uad.alpha=0.5,2"], ["uad"], out, jobs=1, runner=fake_runner)
    assert (r.total, r.ran, r.skipped) == (4, 2, 2)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["aliases"] == {"uad.alpha": "threat.alpha"}


def test_other_base_config_in_same_dir_is_refused(tmp_path):
    from dodgelab.config import load_config

    logs = fake_logs(tmp_path, 1)
    out = tmp_path / "sw"
    run_sweep(logs, ["threat.alpha=1"], ["uad"], out, jobs=1, runner=fake_runner)
    with pytest.raises(UsageError, match="another base config"):
        run_sweep(logs, ["threat.alpha=1"], ["uad"], out, jobs=1, runner=fake_runner,
                  config=load_config(None, ["threat.beta=0.9"]))


SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from pathlib import Path
from sweepfake import fake_runner
from dodgelab.sweep import run_sweep
if __name__ == "__main__":
    logs = sorted(Path({logs!r}).glob("*.mcap"))
    run_sweep(logs, ["threat.alpha=0.5,1,2"], ["uad", "uad-nospatial"], Path({out!r}),
              jobs={jobs}, runner=fake_runner)
"""


@pytest.mark.parametrize("jobs", [1, 2])
def test_killed_sweep_restarts_with_only_the_missing_keys(tmp_path, jobs):
    logs = fake_logs(tmp_path, 4)  # 3 alphas x 2 planners x 4 trials = 24 tasks
    out = tmp_path / "sw"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(tests=str(TESTS), logs=str(logs[0].parent),
                                    out=str(out), jobs=jobs))
    # slow tasks with fat lines, so the kill lands mid-run
    env = dict(os.environ, DODGELAB_FAKE_SLEEP="0.15", DODGELAB_FAKE_PAD="200000")
    proc = subprocess.Popen([sys.executable, str(script)], env=env, start_new_session=True)
    res = out / "results.jsonl"
    t0 = time.time()
    try:
        while time.time() - t0 < 30:
            if res.exists() and res.read_bytes().count(b"\n") >= 5:
                break
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its pool workers
    finally:
        proc.wait(10)
    n_before = res.read_bytes().count(b"\n")
    assert 5 <= n_before < 24, "the kill did not land mid-run"
    keys_before = {json.loads(x)["key"] for x in res.read_bytes().split(b"\n")[:n_before]}
    r = run_sweep(logs, ["threat.alpha=0.5,1,2"], ["uad", "uad-nospatial"], out, jobs=1,
                  runner=fake_runner)
    got = lines(res)
    keys = [g["key"] for g in got]
    assert len(got) == 24 and len(set(keys)) == 24, "duplicates or missing results"
    assert r.skipped == n_before and r.ran == 24 - n_before
    assert keys_before <= set(keys)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_forked_worker_does_not_keep_the_sweeps_lock(tmp_path):
    # a killed sweep's pool worker may still be exiting when the sweep is rerun: it must
    # hold no reference to the lock, or the rerun says "another sweep is writing there"
    log = ResultLog(tmp_path / "results.jsonl")
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: a worker that lingers (its at-fork handlers have run)
        os.write(w, b"x")
        time.sleep(5)
        os._exit(0)
    os.close(w)
    assert os.read(r, 1) == b"x"
    os.close(r)
    try:
        lock_fd, fd = log._lock.fileno(), log._fd
        os.close(lock_fd)  # this process "dies": its descriptors go, without an unlock
        os.close(fd)
        log._fd = -1
        again = ResultLog(tmp_path / "results.jsonl")  # while the child is alive
        again.close()
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        with contextlib.suppress(OSError):
            log._lock.close()
