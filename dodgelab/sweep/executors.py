"""Where sweep tasks run: a local process pool, or a Dask distributed cluster.

Both executors take a module-level function and a list of plain-data tasks and yield
results *as they finish* (completion order), so the caller can stream them to disk.
Tasks and results cross process (or machine) boundaries by pickle, so they must be
plain data: paths, ids, parameter dicts.

* ``local`` — ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` context
  (``jobs`` processes); ``jobs <= 1`` runs in-process, one task after the other.
* ``dask`` — ``distributed.Client(scheduler)`` for a running cluster
  (``tcp://HOST:PORT``; the workers must have dodgelab installed and see the logs at
  the same paths), or, without a scheduler, a ``LocalCluster(n_workers=jobs,
  threads_per_worker=1, processes=True)`` started and stopped here.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from dodgelab.errors import UsageError

EXECUTORS = ("local", "dask")


def iter_local(fn: Callable[[Any], dict[str, Any]], tasks: Sequence[Any], jobs: int
               ) -> Iterator[dict[str, Any]]:
    """Run ``fn`` over ``tasks`` in a spawn process pool; yield results as they finish."""
    if jobs <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield fn(t)
        return
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))
    try:
        pending = {ex.submit(fn, t) for t in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=id):
                yield fut.result()
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def dask_available() -> bool:
    """True when ``distributed`` can be imported (``pip install -e '.[dask]'``)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def iter_dask(fn: Callable[[Any], dict[str, Any]], tasks: Sequence[Any], jobs: int,
              scheduler: str | None = None, task_keys: Sequence[str] | None = None
              ) -> Iterator[dict[str, Any]]:
    """Run ``fn`` over ``tasks`` on Dask; yield results as they finish.

    ``task_keys`` become the Dask keys (stable names: a task resubmitted to the same
    cluster is not run twice at once).
    """
    if not dask_available():
        raise UsageError("--executor dask needs dask[distributed]: pip install -e '.[dask]'")
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler)  # timeout: distributed.comm.timeouts.connect
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot reach the Dask scheduler at {scheduler}: {exc}"
                                 ) from None
        else:
            cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    futures: list[Any] = []
    try:
        if tasks:
            keys = list(task_keys) if task_keys is not None else None
            futures = client.map(fn, list(tasks), key=keys, pure=False)
            for _fut, res in as_completed(futures, with_results=True):
                yield res
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
