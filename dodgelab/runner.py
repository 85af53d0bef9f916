"""One runner for every many-trial command: ``replay`` batches, ``report ablation`` and
``sweep``.

* :class:`TrialTask` — one replay as plain data (log, system, planner, parameter
  overrides, seed, and the outputs wanted: a run folder, or the result dict only).
* :func:`run_group` — the one worker: replays a group of tasks of one trial, guarding
  each (a replay that raises is an unscored result with its ``error``). Tasks of one trial
  whose system perceives independently of the planner share one perception pass
  (:class:`dodgelab.sim.replay.PerceptionCache`; the results are the same as separate
  replays).
* :func:`iter_groups` — where groups run: in-process, a local pool of warm worker
  processes, or Dask; results come back as groups finish.
* sinks — ``replay`` writes ``results.jsonl`` in trial order once all are done;
  ``sweep`` streams to the resumable :class:`dodgelab.sweep.jsonl.ResultLog`;
  ``report ablation`` keeps results in memory and hands them to
  :func:`dodgelab.report.ablation.build_report`, which only turns results into documents.

**Warm workers.** A local pool of ``jobs`` is this process plus ``jobs - 1`` worker
processes, started once, that take group after group while this process replays groups
itself. How the workers start depends on the platform:

* Linux: this process imports the replay stack (:func:`import_replay_stack`) and then
  *forks* the workers before any group runs, so they inherit the imports and start
  working at once, with none of their own; each side then loads the compiled kernels
  from numba's cache in its first group, at the same time (≈ 0.2–0.35 CPU-s each: less
  wall time than one side replaying a whole first group while the other waits). The
  fork happens at a controlled moment, on this process's only thread. A caller with
  background threads (the CLI's progress display) passes ``pause``, a context manager
  that stops them for the fork; if any other thread is still alive then (Python or
  native, counted in ``/proc/self/task``; an OpenBLAS pool is allowed, it stops itself
  at fork), the workers are spawned instead. This process takes groups from the front
  of the (trial-ordered) queue and the workers from the back, so each side keeps to its
  own recordings and their cached perception; only the trial where they meet may be
  perceived twice.
* elsewhere (macOS, Windows: fork is unsafe or absent), and on Linux when forking is not
  safe: the workers are *spawned* right away, each imports the stack once (its
  initializer) while this process works, so their start-up overlaps useful work.

BLAS, OpenMP and numba are held to one thread per worker (spawned workers get
``WORKER_ENV`` before anything is imported there; forked ones inherit this process's
pools and are limited with threadpoolctl), so two workers on two cores do not fight over
threads. Dask workers get the same environment (a ``LocalCluster`` started here) and
the same warm-up (``client.run``); the workers of an external scheduler are warmed but
keep the environment they were started with. A worker that dies (killed, out of memory)
ends the command with one line (:class:`~dodgelab.errors.DodgelabError`, exit code 1);
a sweep resumes from its results file.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, nullcontext, suppress
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dodgelab.config import Config, apply_overrides
from dodgelab.errors import DodgelabError, UsageError
from dodgelab.sim.batch import TrialSpec, atomic_write, guarded

if TYPE_CHECKING:
    from dodgelab.sim.replay import PerceptionCache

EXECUTORS = ("local", "dask")

#: Environment of every worker process: one thread each for BLAS, OpenMP and numba.
WORKER_ENV: dict[str, str] = {k: "1" for k in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}

#: glibc malloc settings of every process that replays many tasks (mallopt): blocks
#: below 32 MiB (glibc's own ceiling for its dynamic threshold) come from the heap, and
#: up to 128 MiB of freed heap is kept instead of returned to the system. With glibc's
#: defaults each replay's numpy temporaries were mapped and unmapped again: 218 k minor
#: page faults for 24 groups of the representative sweep in one process (7.9 against
#: 9.5 CPU-s with these settings, 8 k faults), and two forked processes faulted more
#: still (10.7 CPU-s for the same groups; 8.1 with these). Numbers are unchanged:
#: where memory comes from does not enter any result.
MALLOC_MMAP_THRESHOLD = 32 * 1024 * 1024
MALLOC_TRIM_THRESHOLD = 128 * 1024 * 1024

Progress = Callable[[int, int], None]
#: Stops the caller's background threads while the local pool forks its workers.
Pause = Callable[[], AbstractContextManager[None]]


@dataclass(frozen=True)
class TrialTask:
    """One replay as plain data (picklable: sent to local or Dask workers)."""

    key: str  # stable id of the task (a sweep's resume key)
    log: str
    trial: str
    planner: str | None  # None: the system's own
    params: dict[str, Any] = field(default_factory=dict)  # {"section.key": value} overrides
    factors: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    base: dict[str, Any] = field(default_factory=dict)  # Config.to_dict() of the base config
    system: str = "papt-uad"
    keypoints: str = "recorded"
    topics: dict[str, str] | None = None
    strict: bool = False
    keypoint_options: dict[str, Any] | None = None
    out_dir: str | None = None  # a run folder for the replay's files; None: result only
    rerun: bool = False  # with out_dir: also replay.rrd
    keyed: bool = False  # the result carries ``params`` and ``key`` (sweep lines)

    def config(self) -> Config:
        """The base config with this task's parameter overrides."""
        cfg = apply_overrides(Config(), self.base)
        return apply_overrides(cfg, nest(self.params)) if self.params else cfg


def nest(params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``{'threat.alpha': 1.0}`` -> ``{'threat': {'alpha': 1.0}}`` (for apply_overrides)."""
    out: dict[str, dict[str, Any]] = {}
    for name, v in params.items():
        sec, key = name.split(".", 1)
        out.setdefault(sec, {})[key] = v
    return out


# ---------------------------------------------------------------------------------------
# the worker
# ---------------------------------------------------------------------------------------

def _replay_task(task: TrialTask, cache: PerceptionCache) -> dict[str, Any]:
    from dodgelab.metrics.result import build_result
    from dodgelab.sim.batch import replay_to_dir
    from dodgelab.sim.replay import run_replay

    cfg = task.config()
    if task.out_dir is None:
        def replay() -> dict[str, Any]:
            trace = run_replay(task.log, planner=task.planner, keypoints=task.keypoints,
                               config=cfg, topics=task.topics, seed=task.seed,
                               strict=task.strict, keypoint_options=task.keypoint_options,
                               trial=task.trial, system=task.system, cache=cache)
            return build_result(trace, cfg, task.factors)
    else:
        def replay() -> dict[str, Any]:
            return replay_to_dir(Path(task.log), Path(task.out_dir), planner=task.planner,
                                 keypoints=task.keypoints, config=cfg, topics=task.topics,
                                 seed=task.seed, rerun=task.rerun, strict=task.strict,
                                 keypoint_options=task.keypoint_options,
                                 factors=task.factors, trial=task.trial, system=task.system,
                                 cache=cache)
    result = guarded(replay, task.trial, Path(task.log).name, task.system, task.planner,
                     cfg.hash(), task.factors, task.seed)
    if task.keyed:
        if task.factors:
            result["factors"] = dict(task.factors)
        result["params"] = dict(task.params)
        result["key"] = task.key
    return result


_PROCESS_CACHE: list[PerceptionCache] = []  # this process's cache (a warm worker keeps it)


def process_cache() -> PerceptionCache:
    """This process's :class:`~dodgelab.sim.replay.PerceptionCache`: the last two
    perception passes without kept frames, so a warm worker that takes another group of a
    trial it has just perceived (e.g. the next grid point of a sweep) does not perceive it
    again."""
    if not _PROCESS_CACHE:
        from dodgelab.sim.replay import PerceptionCache

        _PROCESS_CACHE.append(PerceptionCache(max_entries=2))
    return _PROCESS_CACHE[0]


def run_group(tasks: Sequence[TrialTask], cache: PerceptionCache | None = None
              ) -> list[dict[str, Any]]:
    """Worker: replay ``tasks`` (one trial) one after the other, sharing perception where
    the system allows it; one result per task, in task order. ``cache``: a
    :class:`~dodgelab.sim.replay.PerceptionCache` (default: the process's one; a group
    that keeps frames for Rerun gets its own, dropped after the group)."""
    if cache is None:
        if any(t.rerun and t.out_dir for t in tasks):
            from dodgelab.sim.replay import PerceptionCache

            cache = PerceptionCache()
        else:
            cache = process_cache()
    return [_replay_task(t, cache) for t in tasks]


def run_task(task: TrialTask) -> dict[str, Any]:
    """Worker for one task: :func:`run_group` of one."""
    return run_group([task])[0]


def _each(runner: Callable[[TrialTask], dict[str, Any]], tasks: Sequence[TrialTask]
          ) -> list[dict[str, Any]]:
    return [runner(t) for t in tasks]


def group_tasks(tasks: Sequence[TrialTask]) -> list[list[TrialTask]]:
    """Tasks that can share one perception pass (same recording, system, keypoints,
    config, topics, strictness and frames kept; a system with ``perception_shared``),
    grouped; every other task alone. Groups in order of their first task."""
    from dodgelab.systems import load_system

    shares: dict[str, bool] = {}
    groups: dict[str, list[TrialTask]] = {}
    bases: dict[int, str] = {}  # the canonical JSON of each base config object, made once
    # (a sweep's tasks share one dict: 96 dumps of it were most of this function's time)
    for i, t in enumerate(tasks):
        if t.system not in shares:
            try:
                shares[t.system] = bool(getattr(load_system(t.system), "perception_shared",
                                                False))
            except UsageError:  # the worker reports it, per task
                shares[t.system] = False
        if shares[t.system]:
            if id(t.base) not in bases:  # the tasks hold their dicts: an id is not reused
                bases[id(t.base)] = json.dumps(t.base, sort_keys=True, default=str)
            k = json.dumps([t.log, t.system, t.keypoints, bases[id(t.base)],
                            sorted(t.params.items()), t.topics, t.strict, t.keypoint_options,
                            t.rerun], sort_keys=True, default=str)  # the planners of one
            # trial and config
        else:
            k = f"#{i}"
        groups.setdefault(k, []).append(t)
    return list(groups.values())


# ---------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------

def tune_malloc() -> bool:
    """Apply :data:`MALLOC_MMAP_THRESHOLD` and :data:`MALLOC_TRIM_THRESHOLD` to this
    process's glibc malloc (``mallopt``); False where there is no glibc (macOS, Windows,
    musl), where nothing is changed."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    return bool(mallopt(m_mmap_threshold, MALLOC_MMAP_THRESHOLD)
                and mallopt(m_trim_threshold, MALLOC_TRIM_THRESHOLD))


def warm_worker(outputs: bool = True) -> bool:
    """A worker's one-time start: one thread for BLAS pools already loaded, numba's BLAS
    and cffi probes skipped (:func:`dodgelab.skip_numba_blas_probe`), its compiler
    registries deferred (:func:`dodgelab.defer_numba_registries`) and the replay stack
    imported (:func:`import_replay_stack`; already there in a forked worker, which
    leaves the run folders' writer to the first task that writes one, as its parent did:
    ``outputs``). numba's compiler context is set up by
    the first cached kernel, inside the first task (compiling a throw-away function here
    to do it cost ~0.2 CPU-s more)."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # the environment (WORKER_ENV) already holds the threads
        pass
    tune_malloc()
    from dodgelab import defer_numba_registries, skip_numba_blas_probe

    skip_numba_blas_probe()
    defer_numba_registries()  # as the dodgelab command does: cached kernels load lighter
    import_replay_stack(outputs)
    return True


def import_replay_stack(outputs: bool = True) -> None:
    """Import what a replay task runs (the worker's modules; no kernel is loaded).
    ``outputs``: also the writer of a run folder's ``outputs.mcap`` (a task with an
    ``out_dir``; a sweep's tasks return their result only)."""
    if outputs:
        import dodgelab.export.outputs_mcap  # noqa: F401
    import dodgelab.metrics.result  # noqa: F401
    import dodgelab.planning.uad  # noqa: F401
    import dodgelab.sim.replay  # noqa: F401
    import dodgelab.systems.papt_uad  # noqa: F401


class _WorkerEnv:
    """``WORKER_ENV`` in ``os.environ`` while workers are spawned, then restored."""

    def __enter__(self) -> None:
        self._old = {k: os.environ.get(k) for k in WORKER_ENV}
        os.environ.update(WORKER_ENV)

    def __exit__(self, *exc: object) -> None:
        for k, v in self._old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def fork_start() -> bool:
    """Workers may be started by ``fork`` on this platform (Linux; not macOS, where
    system frameworks are not fork-safe, nor Windows, which has no fork)."""
    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


def _blas_pool_threads() -> int:
    """Threads of the OpenBLAS pthreads pools loaded here (0 without threadpoolctl).
    OpenBLAS stops its pool before a fork (a ``pthread_atfork`` handler) and the child
    restarts it on demand, so these threads do not make a fork unsafe."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return 0
    return sum(max(0, int(p.get("num_threads") or 1) - 1) for p in threadpool_info()
               if p.get("internal_api") == "openblas" and p.get("threading_layer") == "pthreads")


def single_threaded() -> bool:
    """True when this process runs on its one thread only: no other Python thread and no
    other OS thread (``/proc/self/task``) but an OpenBLAS pool's. Only then is a fork
    safe: a thread that does not exist cannot hold a lock the child would wait on."""
    if threading.active_count() != 1:
        return False
    allowed = None
    for _ in range(100):  # a thread just joined is listed until its exit completes
        try:
            n = len(os.listdir("/proc/self/task"))
        except OSError:
            return False
        if n == 1:
            return True
        if allowed is None:
            allowed = 1 + _blas_pool_threads()
        if n <= allowed:
            return True
        time.sleep(0.001)
    return False


def forked_worker() -> bool:
    """A forked worker's start: it inherited this process's imports; only the thread
    limits of :func:`warm_worker` are applied (and ``WORKER_ENV`` for anything loaded
    later). Ctrl-C is left to this process, which
    stops its workers (no traceback from a worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(WORKER_ENV)
    return warm_worker(outputs="dodgelab.export.outputs_mcap" in sys.modules)


def spawned_worker() -> bool:
    """A spawned worker's start: :func:`warm_worker`; Ctrl-C is left to this process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return warm_worker()


def _pool_died(exc: BaseException) -> DodgelabError:
    return DodgelabError(f"a worker process died ({exc}); finished results are kept (a "
                         "sweep resumes from its results file): rerun, or use --jobs 1")


def iter_local(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int,
               pause: Pause | None = None, start: str | None = None,
               prepare: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
    """``(index, fn(item))`` as they finish: in-process for ``jobs <= 1`` (or one item),
    else on this process plus ``jobs - 1`` warm workers (see the module docstring).

    ``pause``: stops the caller's background threads while the workers are forked.
    ``start``: ``"fork"`` or ``"spawn"`` (default: fork where :func:`fork_start` allows
    it and, without ``pause``, no other thread runs). ``prepare``: run here once before
    the workers are forked (the imports ``fn`` needs, so the workers inherit them instead
    of importing them again). A worker gets its next item the moment it finishes one (not
    when this process is between two items of its own), and has one queued behind the one
    it runs, so nothing waits long behind a busy worker at the end."""
    if jobs <= 1 or len(items) <= 1:
        for i, it in enumerate(items):
            yield i, fn(it)
        return
    if start is None:
        start = "fork" if fork_start() and (pause is not None or single_threaded()) \
            else "spawn"
    if start not in ("fork", "spawn"):
        raise ValueError(f"start={start!r}: use 'fork' or 'spawn'")
    workers = min(jobs, len(items)) - 1
    # this process takes items from the front, the workers from the back: callers order
    # items trial by trial, so each side keeps to its own trials and their cached
    # perception (only the trial where the two meet is perceived twice)
    todo = deque(range(len(items)))
    pending: dict[Any, int] = {}
    # todo and pending: this thread and the pool's result thread (re-entrant: a future
    # that is done before its callback is added runs the callback at once, here)
    lock = threading.RLock()
    state = {"stop": False}
    ex: ProcessPoolExecutor | None = None

    def submit() -> None:  # under lock
        i = todo.pop()
        fut = ex.submit(fn, items[i])  # type: ignore[union-attr]
        pending[fut] = i
        fut.add_done_callback(refill)

    def top_up() -> None:  # under lock
        # one running and one queued per worker; near the end only one each, so the last
        # items are not left queued behind a busy worker
        depth = 2 * workers if len(todo) > 2 * workers else workers
        while todo and sum(not f.done() for f in pending) < depth:
            submit()

    def refill(_done: Any) -> None:
        # runs in the pool's result thread as a worker's item finishes: its next one
        with lock:
            if state["stop"]:
                return
            with suppress(BrokenProcessPool, RuntimeError):  # broken or shut down: seen
                top_up()  # by this thread in the item's future

    try:
        if start == "fork":
            if prepare is not None:
                prepare()  # imports, inherited by the workers
            with pause() if pause is not None else nullcontext():
                if todo and single_threaded():
                    sys.stdout.flush()  # nothing buffered is written twice
                    sys.stderr.flush()
                    ex = ProcessPoolExecutor(max_workers=workers,
                                             mp_context=mp.get_context("fork"),
                                             initializer=forked_worker)
                    with lock:  # the pool forks all its workers at its first submit
                        top_up()
        if ex is None and todo:
            with _WorkerEnv():  # spawned workers start with one thread per pool
                ex = ProcessPoolExecutor(max_workers=workers,
                                         mp_context=mp.get_context("spawn"),
                                         initializer=spawned_worker)
                with lock:
                    top_up()
        while True:
            with lock:
                done = [(pending.pop(f), f) for f in
                        sorted((f for f in pending if f.done()), key=pending.__getitem__)]
                mine = todo.popleft() if todo else None
                left = bool(pending)
            for i, fut in done:
                yield i, fut.result()
            if mine is not None:  # this process's share
                yield mine, fn(items[mine])
            elif left:
                with lock:
                    waiting = list(pending)
                wait(waiting, return_when=FIRST_COMPLETED)
            elif not done:
                break
    except BrokenProcessPool as exc:
        raise _pool_died(exc) from None
    finally:
        with lock:
            state["stop"] = True
        if ex is not None:
            if pending:  # interrupted or failed: what the workers run is not wanted
                for proc in list((getattr(ex, "_processes", None) or {}).values()):
                    proc.terminate()
            # nothing is cancelled: a broken pool sets every pending future itself
            ex.shutdown(wait=True)


#: The one line a command on Dask gives when the ``dask`` extra is not installed.
DASK_MISSING = "--executor dask needs the dask extra: pip install 'dodgelab[dask]'"


def dask_installed() -> bool:
    """Whether the ``dask`` extra (``dask`` and ``distributed``) is installed, found with
    :func:`importlib.util.find_spec`: nothing is imported (the check before a command
    writes anything; :func:`dask_available` imports, for where Dask is about to run)."""
    import importlib.util

    try:
        return all(importlib.util.find_spec(m) is not None for m in ("dask", "distributed"))
    except (ImportError, ValueError):  # a broken install counts as absent
        return False


def dask_available() -> bool:
    """True when ``distributed`` can be imported (``pip install 'dodgelab[dask]'``)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def dask_local_config() -> dict[str, Any]:
    """Dask settings under which a ``LocalCluster`` is started here (``dask.config.set``;
    its nanny hands them to the workers it spawns):

    * no ``MALLOC_TRIM_THRESHOLD_`` in the workers' environment: the nanny's default
      (64 KiB) also turns off glibc's dynamic mmap threshold, so every large numpy
      temporary of a replay is mapped, faulted in and unmapped anew (≈ 25× the page
      faults of the same tasks in one process; measured 373 k against 15 k minor faults
      and 1.4 against 0.1 system CPU-s for 24 replays, ≈ 40 % more CPU per task);
    * no statistical profiler (a thread sampling every thread's stack every 10 ms) and no
      GIL-contention monitor: they take CPU and the GIL from the task thread, and the
      profiles are never looked at (no dashboard);
    * the event-loop tick (a blocked-loop watchdog, warning after 3 s) every 1 s instead
      of every 20 ms: an idle 2-worker cluster took 0.46 CPU-s per 8 s in this process
      (scheduler and client) and 0.2 in each worker with it, 0.20 and 0.07 without; on 2
      cores that is CPU taken from the workers.

    BLAS/OpenMP thread counts stay at one (``WORKER_ENV`` is passed as the workers'
    environment as well)."""
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return {"distributed.nanny.pre-spawn-environ": environ,
            "distributed.worker.profile.enabled": False,
            "distributed.admin.system-monitor.gil.enabled": False,
            "distributed.admin.tick.interval": "1s"}


def local_cluster(n_workers: int) -> Any:
    """The Dask ``LocalCluster`` :func:`iter_dask` starts without a scheduler address:
    ``n_workers`` processes (at least one) of one thread each, ``WORKER_ENV`` in their
    environment, started under :func:`dask_local_config`."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(dask_local_config()):
        return LocalCluster(n_workers=max(1, n_workers), threads_per_worker=1,
                            processes=True, dashboard_address=None, env=dict(WORKER_ENV))


def iter_dask(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int,
              scheduler: str | None = None, keys: Sequence[str] | None = None
              ) -> Iterator[tuple[int, Any]]:
    """``(index, fn(item))`` on Dask as they finish: the cluster at ``scheduler``
    (``tcp://HOST:PORT``; the workers must have dodgelab installed and see the logs at the
    same paths) or, without one, a ``LocalCluster(n_workers=jobs, threads_per_worker=1)``
    started and stopped here. ``keys`` become the Dask keys (stable names: an item
    resubmitted to the same cluster is not run twice at once)."""
    if not dask_available():
        raise UsageError(DASK_MISSING)
    from distributed import Client, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler)  # timeout: distributed.comm.timeouts.connect
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot reach the Dask scheduler at {scheduler}: {exc}"
                                 ) from None
        else:
            cluster = local_cluster(jobs)
            client = Client(cluster)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    futures: list[Any] = []
    try:
        if items:
            client.run(warm_worker)
            names = list(keys) if keys else [None] * len(items)
            home = _dask_homes(client, len(items))
            # each worker prefers a contiguous block of the (trial-ordered) items, run in
            # order, so it keeps to its own trials and their cached perception, as the
            # local pool does; the scheduler may still move an item to an idle worker
            # submitted round-robin over the blocks, so every worker's first item goes
            # out at once (submitting costs the client ~10–20 ms an item: in block
            # order the second worker waited ~0.25 s for its first of 12)
            order = _round_robin(home)
            futures = [client.submit(fn, items[i], key=names[i], pure=False, priority=-i,
                                     **({} if home[i] is None else
                                        {"workers": [home[i]], "allow_other_workers": True}))
                       for i in order]
            index = {f.key: i for i, f in zip(order, futures, strict=True)}
            for fut, res in as_completed(futures, with_results=True):
                yield index[fut.key], res
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()


def _round_robin(home: Sequence[str | None]) -> list[int]:
    """Indices of ``home`` taking one item of each worker's block in turn (blocks in
    order of their first item, each block in order)."""
    blocks: dict[str | None, list[int]] = {}
    for i, w in enumerate(home):
        blocks.setdefault(w, []).append(i)
    return [i for turn in itertools.zip_longest(*blocks.values()) for i in turn
            if i is not None]


def _dask_homes(client: Any, n: int) -> list[str | None]:
    """The preferred worker of each of ``n`` items: contiguous blocks, one per worker in
    address order, sized by its threads (None for all with fewer than two workers)."""
    workers = client.scheduler_info(n_workers=-1).get("workers", {})
    addrs = sorted(workers)
    if len(addrs) < 2:
        return [None] * n
    threads = [max(1, int(workers[a].get("nthreads") or 1)) for a in addrs]
    total, out, acc = sum(threads), [], 0
    for a, t in zip(addrs, threads, strict=True):
        acc += t
        out += [a] * (round(n * acc / total) - len(out))
    return out


def iter_groups(groups: Sequence[Sequence[TrialTask]], executor: str = "local", jobs: int = 1,
                scheduler: str | None = None,
                runner: Callable[[TrialTask], dict[str, Any]] | None = None,
                pause: Pause | None = None
                ) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """``(group index, its results)`` as groups finish. ``runner`` replaces the replay of
    one task (tests inject a cheap module-level function the workers can import);
    ``pause`` stops the caller's background threads while local workers are forked
    (:func:`iter_local`)."""
    if executor not in EXECUTORS:
        raise UsageError(f"--executor {executor!r}: use one of {', '.join(EXECUTORS)}")
    fn: Callable[[Any], list[dict[str, Any]]] = run_group if runner is None else \
        partial(_each, runner)
    items = [list(g) for g in groups]
    if executor == "local":
        outputs = any(t.out_dir for g in items for t in g)
        return iter_local(fn, items, jobs, pause=pause,
                          prepare=None if runner is not None else
                          partial(import_replay_stack, outputs=outputs))
    return iter_dask(fn, items, jobs, scheduler,
                     keys=[_group_key(g) for g in items])


def _group_key(group: Sequence[TrialTask]) -> str:
    """A stable Dask key for a group of tasks (a hash of their keys)."""
    import hashlib

    blob = "\n".join(t.key for t in group).encode("utf-8")
    return f"dodgelab-{hashlib.sha256(blob).hexdigest()[:24]}"


# ---------------------------------------------------------------------------------------
# replay batches
# ---------------------------------------------------------------------------------------

def replay_batch(specs: list[TrialSpec], out_root: Path, planner: str | None = None,
                 keypoints: str = "recorded", config: Config | None = None,
                 topics: dict[str, str] | None = None, seed: int = 0, rerun: bool = False,
                 jobs: int = 1, strict: bool = False, keypoint_options: dict | None = None,
                 progress: Progress | None = None, system: str = "papt-uad",
                 pause: Pause | None = None) -> Path:
    """Replay every trial into ``out_root/<trial>/`` and write ``out_root/results.jsonl``.

    Results are written in trial order whatever ``jobs`` is, so the file is identical
    for ``--jobs 1`` and ``--jobs 2``; ``progress(done, total)`` follows trial order too.
    A trial that fails is recorded with its error. ``pause``: see :func:`iter_local`.
    """
    cfg = config or Config()
    out_root.mkdir(parents=True, exist_ok=True)
    base = cfg.to_dict()
    tasks = [TrialTask(s.trial, str(s.log), s.trial, planner, {}, dict(s.factors), seed, base,
                       system, keypoints, topics, strict, keypoint_options,
                       str(out_root / s.trial), rerun) for s in specs]
    results: dict[int, dict[str, Any]] = {}
    shown = 0
    for i, res in iter_groups([[t] for t in tasks], "local", jobs, pause=pause):
        results[i] = res[0]
        while shown in results:  # in trial order, as the results file
            shown += 1
            if progress:
                progress(shown, len(tasks))
    lines = "".join(json.dumps(results[i], sort_keys=True, allow_nan=False) + "\n"
                    for i in range(len(tasks)))
    atomic_write(out_root / "results.jsonl", lines)
    return out_root / "results.jsonl"


# ---------------------------------------------------------------------------------------
# report ablation: replay what is missing, then the (pure) report
# ---------------------------------------------------------------------------------------

def run_dir_for(out_dir: Path, system: str, planner: str, trial: str) -> Path:
    """``OUT/runs/<planner>/<trial>`` (``OUT/runs/<system>/<trial>`` for another system)."""
    from dodgelab.report.tables import DEFAULT_SYSTEM

    name = planner if system == DEFAULT_SYSTEM else system
    return out_dir / "runs" / name / trial


def planned_arms(planners: Sequence[str], systems: Sequence[str] | None
                 ) -> list[tuple[str, str]]:
    """(system, planner) pairs to replay: the planners under papt-uad, one run per other system.

    Another system runs with its own planner, named like the system (``lu2022``).
    """
    from dodgelab.report.tables import DEFAULT_SYSTEM

    systems = list(systems or [DEFAULT_SYSTEM])
    arms = [(DEFAULT_SYSTEM, p) for p in planners] if DEFAULT_SYSTEM in systems else []
    arms += [(s, s) for s in systems if s != DEFAULT_SYSTEM]
    return arms


def _reusable(path: Path, trial: str, system: str, planner: str, config_hash: str,
              log: Path | None = None) -> dict[str, Any] | None:
    """The stored result at ``path`` if it came from this trial, arm, config, dodgelab
    version and (given ``log``) the same recording bytes; else None."""
    try:
        r = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    from dodgelab import __version__
    from dodgelab.report.tables import DEFAULT_SYSTEM, system_of
    from dodgelab.sim.replay import log_identity

    if (r.get("trial") == trial and r.get("config_hash") == config_hash
            and system_of(r) == system
            and (system != DEFAULT_SYSTEM or r.get("planner") == planner)
            and r.get("dodgelab_version") == __version__
            and (log is None or r.get("log_id") == log_identity(log))):
        return r
    return None


def run_ablation(inputs: Sequence[Path], planners: Sequence[str],
                 systems: Sequence[str] | None, out_dir: Path,
                 from_results: Sequence[Path] | None = None, jobs: int = 1,
                 config: Config | None = None, command: str = "",
                 progress: Progress | None = None, pause: Pause | None = None) -> Path:
    """Replay every (trial, arm) not already in ``from_results`` or ``OUT/runs`` (into
    ``OUT/runs/<planner>/<trial>/``), then write the report from the results.

    ``inputs`` are recordings, folders or ``suite.json`` files (may be empty with
    ``from_results``). The arms of one trial under ``papt-uad`` are one task group (one
    perception pass). ``pause``: see :func:`iter_local`. Returns the path of ``report.md``.
    """
    from dodgelab.report.ablation import build_report, load_results
    from dodgelab.report.tables import Arm, arm_of
    from dodgelab.sim.batch import collect_trials

    cfg = config or Config()
    out_dir = Path(out_dir)
    planners = list(planners)
    results, runs = load_results(list(from_results or []))
    specs = collect_trials(list(inputs)) if inputs else []
    if not specs and not results:
        raise UsageError("nothing to report: give recordings, folders or a suite.json, "
                         "or --from-results FILE")
    have = {(str(r["trial"]), arm_of(r)) for r in results}
    todo: list[TrialTask] = []
    reused: list[tuple[str, dict[str, Any], Path]] = []
    h, base = cfg.hash(), cfg.to_dict()
    for spec in specs:
        for system, planner in planned_arms(planners, systems):
            if (spec.trial, Arm(system, planner)) in have:
                continue
            rd = run_dir_for(out_dir, system, planner, spec.trial)
            old = _reusable(rd / "result.json", spec.trial, system, planner, h, spec.log)
            if old is not None:
                reused.append((spec.trial, old, rd))
            else:
                todo.append(TrialTask(f"{spec.trial}/{system}/{planner}", str(spec.log),
                                      spec.trial, planner, {}, dict(spec.factors), 0, base,
                                      system, out_dir=str(rd)))
    new: dict[str, dict[str, Any]] = {}
    total = len(todo)
    done = 0
    if progress:
        progress(0, total)
    groups = group_tasks(todo)
    for gi, res in iter_groups(groups, "local", jobs, pause=pause):
        for t, r in zip(groups[gi], res, strict=True):
            new[t.key] = r
        done += len(res)
        if progress:
            progress(done, total)
    for t in todo:
        r = new[t.key]
        if (Path(str(t.out_dir)) / "trace.npz").is_file() and not r.get("error"):
            runs[(arm_of(r).label, t.trial)] = Path(str(t.out_dir))
    for trial, r, rd in reused:
        if (rd / "trace.npz").is_file():
            runs[(arm_of(r).label, trial)] = rd
    by_key = {(t, arm_of(r)): r for t, r, _ in reused}
    by_key.update({(t.trial, Arm(t.system, str(t.planner))): new[t.key] for t in todo})
    ordered = list(results)
    for spec in specs:
        for system, planner in planned_arms(planners, systems):
            r = by_key.get((spec.trial, Arm(system, planner)))
            if r is not None:
                ordered.append(r)
    sel_systems = list(systems) if systems else None
    return build_report(ordered, out_dir, command, planners, sel_systems, runs=runs)
