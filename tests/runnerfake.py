"""What a runner worker process looks like from inside (importable by spawned workers)."""

from __future__ import annotations

import os
import sys
import time
from typing import Any

#: Set by a test in its own process: a forked worker inherits the value, a spawned one
#: starts with None.
MARK: int | None = None
#: The keys this process has "perceived" (a stand-in for the perception cache).
SEEN: list[str] = []


def worker_facts(item: int) -> dict[str, Any]:
    """The worker's pid, its thread environment, whether the replay stack is loaded and
    the :data:`MARK` it sees."""
    from dodgelab.runner import WORKER_ENV

    return {"item": item, "pid": os.getpid(),
            "env": {k: os.environ.get(k) for k in WORKER_ENV},
            "warm": "dodgelab.sim.replay" in sys.modules, "mark": MARK}


def keyed_facts(item: tuple[str, int]) -> dict[str, Any]:
    """For ``(key, n)``: the keys this process had seen before it (then ``key`` is seen)."""
    key, _ = item
    before = list(SEEN)
    SEEN.append(key)
    time.sleep(0.02)
    return {"pid": os.getpid(), "seen_before": before, "key": key}


def die_in_worker(item: int) -> int:
    """Return ``item`` in the process whose pid is :data:`MARK`; any other process (a
    worker) dies at once, as a killed or crashed worker would."""
    if os.getpid() != MARK:
        os._exit(3)
    time.sleep(0.05)
    return item


def slow_in_worker(item: int) -> int:
    """``item``'s pid, after 0.3 s in a worker and 0.01 s in the process whose pid is
    :data:`MARK`."""
    time.sleep(0.01 if os.getpid() == MARK else 0.3)
    return os.getpid()


def fast_in_worker(item: int) -> int:
    """``item``'s pid, after 0.02 s, but 2 s for item 1 in the process whose pid is
    :data:`MARK`."""
    time.sleep(2.0 if os.getpid() == MARK and item == 1 else 0.02)
    return os.getpid()


def slow_first_in_main(item: int) -> int:
    """``item``'s pid, after 0.02 s, but 2 s for item 0 in the process whose pid is
    :data:`MARK`."""
    time.sleep(2.0 if os.getpid() == MARK and item == 0 else 0.02)
    return os.getpid()
