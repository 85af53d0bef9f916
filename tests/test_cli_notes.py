"""What the console adds beside the result files: the replay table's ``note`` column says
why a scored trial failed, and a cold numba kernel cache is announced once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dodgelab.cli import COMPILE_NOTE, _print_results

ROOT = Path(__file__).resolve().parents[1]


def _result(trial: str, success: bool | None, **scoring: object) -> dict:
    return {"trial": trial, "planner": "uad", "d_min_m": 0.3, "success": success,
            "error": None, "events": {"risk_detected": 1.5, "release": 1.4},
            "scoring": {"status": "scored", "reason": None, "failure": None, **scoring}}


def _notes(capsys: pytest.CaptureFixture[str], results: list[dict]) -> dict[str, str]:
    """The note cell of each trial's row, as printed."""
    _print_results(results)
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        cells = [c.strip() for c in line.split("│")]
        if len(cells) == 7 and cells[0] in {r["trial"] for r in results}:
            rows[cells[0]] = cells[6]
    assert set(rows) == {r["trial"] for r in results}
    return rows


def test_a_scored_failure_notes_its_class(capsys: pytest.CaptureFixture[str]) -> None:
    errored = _result("e", None, status="replay_error")
    errored["error"] = "ValueError: boom"
    notes = _notes(capsys, [
        _result("ok", True),
        _result("unsafe", False, failure="plan_unsafe"),
        _result("late", False, failure="detected_late", reason="track gap 0.2 s"),
        _result("gone", None, status="no_release", reason="no throw"),
        _result("kept", True, reason="track gap 0.2 s"),
        errored,
    ])
    assert notes == {"ok": "", "unsafe": "plan_unsafe",
                     "late": "detected_late; track gap 0.2 s",
                     "gone": "unscored: no_release", "kept": "track gap 0.2 s",
                     "e": "ValueError: boom"}


def test_the_smoke_failure_shows_in_the_table(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    """smoke-0001 with uad is a scored ``plan_unsafe`` failure (its result.json); the
    table's note says so."""
    from dodgelab.sim.batch import replay_to_dir

    res = replay_to_dir(ROOT / "sample_logs" / "smoke" / "smoke-0001.mcap", tmp_path / "r",
                        planner="uad", rerun=False, trial="smoke-0001")
    on_disk = json.loads((tmp_path / "r" / "result.json").read_text())
    assert on_disk["success"] is False and on_disk["scoring"]["failure"] == "plan_unsafe"
    assert _notes(capsys, [res]) == {"smoke-0001": "plan_unsafe"}


_PROBE = '''
import numba

def f(x):
    return x + 1

def g(x):
    return x * 2.0

def h(x):
    return x - 1

cached_f = numba.njit(cache=True)(f)
cached_g = numba.njit(cache=True)(g)
plain_h = numba.njit(h)
'''

_RUN = '''
import os, sys
sys.path.insert(0, sys.argv[1])
import numba
from dodgelab.cli import note_kernel_compiles
note_kernel_compiles(prefix="probe_")
note_kernel_compiles(prefix="probe_")  # a second call adds nothing
import probe_kernels as k
if "plain" in sys.argv[2:]:
    k.plain_h(1)  # compiled every run (no cache): no note
if "child" in sys.argv[2:]:
    pid = os.fork()
    if pid == 0:  # a forked worker compiles: the note is the parent's, not its
        k.cached_f(1)
        os._exit(0)
    os.waitpid(pid, 0)
k.cached_f(1)
k.cached_g(1.0)
k.cached_f(2)
print("done")
'''


def _run(folder: Path, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _RUN, str(folder), *flags], cwd=ROOT,
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(folder / "nc")})


def test_a_cold_kernel_cache_is_announced_once(tmp_path: Path) -> None:
    (tmp_path / "probe_kernels.py").write_text(_PROBE)
    note = f"note: {COMPILE_NOTE}"
    plain = _run(tmp_path, "plain")  # cached kernels: none compiled yet
    assert plain.returncode == 0, plain.stderr
    assert plain.stderr.splitlines() == [note], plain.stderr
    warm = _run(tmp_path, "plain")  # both cached now; the uncached one stays silent
    assert warm.returncode == 0 and warm.stderr == "", warm.stderr


def test_a_forked_worker_compiling_prints_no_note(tmp_path: Path) -> None:
    (tmp_path / "probe_kernels.py").write_text(_PROBE)
    r = _run(tmp_path, "child")  # the child compiles (cold) and caches cached_f first
    assert r.returncode == 0, r.stderr
    # the parent then loads cached_f but compiles cached_g: one note, its own
    assert r.stderr.splitlines() == [f"note: {COMPILE_NOTE}"], r.stderr
