"""The local pool: how its workers start (forked on Linux once this process has imported
what the items need, before any item runs; spawned elsewhere or when a thread would make
a fork unsafe), what they inherit, and how they end (a dead worker is one clear error;
Ctrl-C leaves no process behind)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import runnerfake
from runnerfake import (
    die_in_worker,
    fast_in_worker,
    keyed_facts,
    slow_first_in_main,
    slow_in_worker,
    worker_facts,
)

from dodgelab.errors import DodgelabError
from dodgelab.runner import (
    WORKER_ENV,
    fork_start,
    iter_local,
    single_threaded,
    warm_worker,
)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sample_logs" / "smoke"
linux = pytest.mark.skipif(not fork_start(), reason="workers fork on Linux only")


@pytest.fixture
def alone(request):
    """These tests need this process to have one thread (a fork is made only then): when
    an earlier test left one running (Dask's and Rerun's stay for the session), the test
    runs in a fresh pytest process instead, and passes or fails there."""
    if single_threaded() or os.environ.get("DODGELAB_TEST_ALONE") or not fork_start():
        return
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        request.node.nodeid], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, DODGELAB_TEST_ALONE="1"))
    assert r.returncode == 0, r.stdout[-3000:]
    pytest.skip("passed in a fresh process (this one has other threads)")


@pytest.fixture
def marked(alone, monkeypatch):
    monkeypatch.setattr(runnerfake, "MARK", os.getpid())
    monkeypatch.setattr(runnerfake, "SEEN", [])
    return os.getpid()


def _workers(got: dict) -> list[dict]:
    return [g for g in got.values() if g["pid"] != os.getpid()]


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_both_starts_give_every_item_once_to_this_process_and_one_warm_worker(marked, start):
    if start == "fork" and not fork_start():
        pytest.skip("fork is Linux only")
    got = dict(iter_local(worker_facts, list(range(8)), jobs=2, start=start))
    assert sorted(got) == list(range(8)) and all(g["item"] == i for i, g in got.items())
    assert got[0]["pid"] == os.getpid()  # this process always takes the first item
    w = _workers(got)
    assert w and len({g["pid"] for g in w}) == 1
    assert all(g["env"] == WORKER_ENV and g["warm"] for g in w)
    # a forked worker inherited this process's state, a spawned one started afresh
    assert {g["mark"] for g in w} == ({marked} if start == "fork" else {None})


@linux
def test_default_start_forks_when_this_process_has_one_thread(marked):
    assert single_threaded(), (threading.enumerate(), os.listdir("/proc/self/task"))
    got = dict(iter_local(worker_facts, list(range(6)), jobs=2))
    assert {g["mark"] for g in _workers(got)} == {marked}


@linux
def test_a_live_thread_means_spawn_unless_the_caller_pauses_it(marked):
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(0.01):
            pass

    box = {"thread": threading.Thread(target=beat, daemon=True)}
    box["thread"].start()

    @contextmanager
    def pause():
        stop.set()
        box["thread"].join()
        try:
            yield
        finally:
            stop.clear()
            box["thread"] = threading.Thread(target=beat, daemon=True)
            box["thread"].start()

    try:
        assert not single_threaded()
        got = dict(iter_local(worker_facts, list(range(6)), jobs=2))
        assert {g["mark"] for g in _workers(got)} == {None}  # spawned
        got = dict(iter_local(worker_facts, list(range(6)), jobs=2, pause=pause))
        assert {g["mark"] for g in _workers(got)} == {marked}  # forked in the pause
        assert box["thread"].is_alive()  # and the caller's thread runs again
    finally:
        stop.set()
        box["thread"].join()


@linux
def test_workers_fork_after_prepare_and_before_any_item_runs(marked):
    items = [(k, n) for k in "abc" for n in range(4)]
    got = dict(iter_local(keyed_facts, items, jobs=2,
                          prepare=lambda: runnerfake.SEEN.append("prepared")))
    assert sorted(got) == list(range(len(items)))
    w = sorted(i for i, g in got.items() if g["pid"] != os.getpid())
    assert w
    # the worker's first item was the last one queued; it inherited what prepare left and
    # nothing of this process's first item (which had not run yet: no serial first item)
    assert got[max(w)]["seen_before"] == ["prepared"]
    assert got[0]["pid"] == os.getpid() and got[0]["seen_before"] == ["prepared"]


@linux
def test_the_worker_runs_while_this_process_runs_its_first_item(marked):
    # this process's first item takes 2 s: a worker forked only after it would share the
    # seven others with this process; forked before it, it has taken them all by then
    from dodgelab.runner import import_replay_stack

    # prepare as a real sweep does: the worker has nothing to import after the fork
    got = dict(iter_local(slow_first_in_main, list(range(8)), jobs=2, start="fork",
                          prepare=import_replay_stack))
    assert sorted(i for i, pid in got.items() if pid != marked) == [1, 2, 3, 4, 5, 6, 7]


def test_a_slow_worker_has_at_most_one_item_queued_behind_it(marked):
    got = dict(iter_local(slow_in_worker, list(range(8)), jobs=2))
    assert sorted(got) == list(range(8))
    by_worker = sorted(i for i, pid in got.items() if pid != marked)
    # this process ran its own items quickly; the worker got the first two queued (one
    # running, one waiting) and no more, since each item of its own goes out only as
    # it finishes one
    assert by_worker == [6, 7]


def test_a_fast_worker_gets_its_next_item_while_this_process_is_busy(marked):
    warm_worker()  # as the first item of a real replay would have: nothing left to import
    got = dict(iter_local(fast_in_worker, list(range(8)), jobs=2))
    assert sorted(got) == list(range(8))
    by_worker = sorted(i for i, pid in got.items() if pid != marked)
    # this process took item 0, then item 1 (2 s); meanwhile the worker took one item
    # after another, all the rest (were it fed only when this process is between two
    # items of its own, it would have run out after two)
    assert by_worker == [2, 3, 4, 5, 6, 7]


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_a_worker_that_dies_is_one_clear_error(marked, start):
    if start == "fork" and not fork_start():
        pytest.skip("fork is Linux only")
    with pytest.raises(DodgelabError, match="worker process died") as err:
        list(iter_local(die_in_worker, list(range(6)), jobs=2, start=start))
    assert type(err.value) is DodgelabError and err.value.exit_code == 1
    assert "\n" not in str(err.value)


def _group(pgid: int) -> list[int]:
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[2]) == pgid:
                pids.append(int(d))
    return pids


@linux
@pytest.mark.skipif(not (SMOKE / "smoke-0002.mcap").is_file(), reason="no smoke logs")
def test_ctrl_c_on_a_sweep_leaves_no_process_behind(tmp_path):
    logs = [str(SMOKE / f"smoke-000{i}.mcap") for i in range(3)]
    cmd = [sys.executable, "-m", "dodgelab.cli", "sweep", *logs, "--param",
           "threat.alpha=0.25,0.5,0.75,1,1.5,2,3,4", "--planners", "uad", "--out",
           str(tmp_path / "sw"), "--jobs", "2"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.monotonic()
        while len(_group(proc.pid)) < 2 and time.monotonic() - t0 < 60:
            time.sleep(0.02)  # until the worker is forked
        assert len(_group(proc.pid)) >= 2, "no worker started"
        time.sleep(0.3)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    t0 = time.monotonic()
    while _group(proc.pid) and time.monotonic() - t0 < 5:
        time.sleep(0.05)
    assert _group(proc.pid) == []  # no worker (or helper) outlives the command
    stderr = proc.stderr.read().decode()
    assert "Traceback" not in stderr
    assert proc.returncode == 130 and "error: interrupted" in stderr  # the shell's Ctrl-C code


@pytest.mark.parametrize("bar", [False, True])
def test_the_cli_progress_is_paused_to_one_thread_and_resumes(alone, monkeypatch, bar):
    import dodgelab.cli as cli

    monkeypatch.setattr(cli, "interactive", lambda: bar)  # rich bar, or plain heartbeat
    with cli.Progress("test", 3) as prog:
        assert threading.active_count() == 2 and not single_threaded()
        with prog.paused():
            assert threading.active_count() == 1 and single_threaded()
        assert threading.active_count() == 2
        prog.update(1, 3)
    time.sleep(0.05)


@linux
@pytest.mark.skipif(not (SMOKE / "smoke-0001.mcap").is_file(), reason="no smoke logs")
def test_a_sweep_on_forked_workers_gives_the_bytes_of_one_process(alone, tmp_path):
    from dodgelab.sweep import run_sweep

    logs = [SMOKE / "smoke-0000.mcap", SMOKE / "smoke-0001.mcap"]
    grid = ["threat.alpha=0.5,1,2"]
    one = run_sweep(logs, grid, ["uad", "hover"], tmp_path / "one", jobs=1)
    two = run_sweep(logs, grid, ["uad", "hover"], tmp_path / "two", jobs=2)
    assert one.failed == two.failed == 0 and one.ran == two.ran == 12
    a = sorted(one.path.read_bytes().splitlines())
    b = sorted(two.path.read_bytes().splitlines())
    assert a == b and len(set(a)) == 12


def test_dask_items_prefer_contiguous_blocks_one_per_worker():
    from dodgelab.runner import _dask_homes

    class FakeClient:
        def __init__(self, workers):
            self.workers = workers

        def scheduler_info(self, n_workers=5):
            assert n_workers == -1  # every worker, not the first few
            return {"workers": self.workers}

    two = FakeClient({"tcp://b:2": {"nthreads": 1}, "tcp://a:1": {"nthreads": 1}})
    assert _dask_homes(two, 5) == ["tcp://a:1"] * 2 + ["tcp://b:2"] * 3
    assert _dask_homes(two, 12) == ["tcp://a:1"] * 6 + ["tcp://b:2"] * 6
    weighted = FakeClient({"tcp://a:1": {"nthreads": 3}, "tcp://b:2": {"nthreads": 1}})
    assert _dask_homes(weighted, 8) == ["tcp://a:1"] * 6 + ["tcp://b:2"] * 2
    assert _dask_homes(FakeClient({"tcp://a:1": {"nthreads": 2}}), 3) == [None] * 3


@linux
def test_three_jobs_fork_two_workers(marked):
    warm_worker()
    got = dict(iter_local(slow_in_worker, list(range(12)), jobs=3))
    assert sorted(got) == list(range(12))
    pids = set(got.values())
    assert len(pids) == 3 and os.getpid() in pids


def test_dask_items_go_out_round_robin_over_the_blocks():
    from dodgelab.runner import _round_robin

    home = ["a"] * 3 + ["b"] * 5
    order = _round_robin(home)
    assert sorted(order) == list(range(8))  # every item once
    assert order[:2] == [0, 3]  # each worker's first item goes out first
    for w in "ab":  # and each block keeps its order
        mine = [i for i in order if home[i] == w]
        assert mine == sorted(mine)
    assert _round_robin([None] * 3) == [0, 1, 2]
