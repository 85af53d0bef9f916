"""Crash-safe, resumable JSONL result streams.

:class:`ResultLog` owns ``DIR/results.jsonl`` for one sweep:

* on open it takes an exclusive ``flock`` on ``DIR/.results.lock`` (two sweeps can't
  interleave lines in one file), reads the lines already there, and if the last line is
  torn (no trailing newline: the writer was killed mid-write) truncates the file back to
  the last newline — so every line left is complete;
* :meth:`ResultLog.append` writes one full line with a single ``write`` on an
  ``O_APPEND`` descriptor, then ``fsync`` — a result is either wholly on disk or absent;
* :attr:`ResultLog.keys` are the finished keys, so a restart skips them.
"""

from __future__ import annotations

import fcntl
import json
import os
import weakref
from pathlib import Path
from types import TracebackType
from typing import Any

from dodgelab.errors import ConfigError, UsageError


def repair_tail(path: Path) -> int:
    """Truncate a torn last line (bytes after the last newline); returns bytes removed."""
    if not path.exists():
        return 0
    size = path.stat().st_size
    if size == 0:
        return 0
    with open(path, "rb+") as f:
        # scan back from the end in blocks for the last b"\n"
        pos, block = size, 65536
        while pos > 0:
            start = max(0, pos - block)
            f.seek(start)
            chunk = f.read(pos - start)
            i = chunk.rfind(b"\n")
            if i >= 0:
                keep = start + i + 1
                break
            pos = start
        else:
            keep = 0
        if keep < size:
            f.truncate(keep)
            f.flush()
            os.fsync(f.fileno())
        return size - keep


def read_lines(path: Path) -> list[dict[str, Any]]:
    """Parse every line of a (repaired) JSONL file; a bad complete line is an error."""
    out = []
    if not path.exists():
        return out
    with open(path, encoding="utf-8") as f:
        for i, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ConfigError(f"{path}:{i}: corrupt result line ({exc.msg}); it was not "
                                  "written by dodgelab sweep — fix or remove it") from None
            if not isinstance(obj, dict):
                raise ConfigError(f"{path}:{i}: a result line must be a JSON object")
            out.append(obj)
    return out


def dumps_line(obj: dict[str, Any]) -> bytes:
    """One canonical JSON line (sorted keys, no NaN), newline-terminated."""
    return (json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":"))
            + "\n").encode("utf-8")


_OPEN: weakref.WeakSet[ResultLog] = weakref.WeakSet()  # open logs of this process


def _drop_in_child() -> None:
    """After a fork, in the child (a pool worker): point the inherited descriptors of every
    open log at /dev/null, so the child holds no reference to the lock file's open file
    description. The lock is then released the moment the parent ends, even while a
    killed worker is still exiting. (``flock(LOCK_UN)`` here would release the parent's
    lock: it is the same description.)"""
    logs = list(_OPEN)
    if not logs:
        return
    null = os.open(os.devnull, os.O_RDWR)
    try:
        for log in logs:
            for fd in (log._fd, -1 if log._lock.closed else log._lock.fileno()):
                if fd >= 0:
                    os.dup2(null, fd)
    finally:
        os.close(null)


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_in_child)


class SweepBusyError(UsageError):
    """Another sweep holds the output folder's lock (it is writing there)."""


class ResultLog:
    """Append-only, fsync'd, exclusively locked ``results.jsonl`` with the finished keys
    (a forked child does not inherit the lock or the file: :func:`_drop_in_child`)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.path.parent / ".results.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise SweepBusyError(f"{self.path.parent}: another sweep is writing there; wait for "
                             "it or use another --out") from None
        self.repaired_bytes = repair_tail(self.path)
        self.existing = read_lines(self.path)
        self.keys: set[str] = {str(r["key"]) for r in self.existing if "key" in r}
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        _OPEN.add(self)

    def append(self, result: dict[str, Any]) -> bool:
        """Write ``result`` as one line (fsync'd); False (nothing written) if its key is done."""
        key = str(result["key"])
        if key in self.keys:
            return False
        data = dumps_line(result)
        n = os.write(self._fd, data)
        while n < len(data):  # a short write on a regular file is rare; finish the line
            n += os.write(self._fd, data[n:])
        os.fsync(self._fd)
        self.keys.add(key)
        return True

    def close(self) -> None:
        """Close the file and release the lock."""
        _OPEN.discard(self)
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if not self._lock.closed:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_UN)
            self._lock.close()

    def __enter__(self) -> ResultLog:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
