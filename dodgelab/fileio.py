"""Result files written whole or not at all: canonical JSON and the write-then-rename
every command uses (``replay``, ``report``, ``sweep``, ``--json``)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def dumps(obj: Any) -> str:
    """Canonical JSON used for every result file (sorted keys, stable floats)."""
    return json.dumps(obj, sort_keys=True, indent=2, allow_nan=False) + "\n"


def atomic_write(path: Path, text: str | bytes) -> None:
    """Write ``path`` via a temporary sibling and a rename."""
    tmp = path.with_name(path.name + ".part")
    if isinstance(text, str):
        tmp.write_text(text, encoding="utf-8")
    else:
        tmp.write_bytes(text)
    os.replace(tmp, path)
