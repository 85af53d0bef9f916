"""What a runner worker process looks like from inside (importable by spawned workers)."""

from __future__ import annotations

import os
import sys
from typing import Any


def worker_facts(item: int) -> dict[str, Any]:
    """The worker's pid, its thread environment and whether the replay stack is loaded."""
    from dodgelab.runner import WORKER_ENV

    return {"item": item, "pid": os.getpid(),
            "env": {k: os.environ.get(k) for k in WORKER_ENV},
            "warm": "dodgelab.sim.replay" in sys.modules}
