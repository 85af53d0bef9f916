"""How a ``dodgelab sweep`` command process ends and what it holds while it runs: a local
sweep that succeeded ends by the console script's fast exit once its files are final,
with the same files and output as a normal exit; a sweep that failed (bad input, failed
tasks) keeps Python's own exit; the cyclic GC held during start-up is running again by
the time tasks run, through the console script and through ``python -m dodgelab.cli``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"

#: Python's own exit sequence runs threading's exit hooks before ``atexit``: this probe
#: writes ``normal exit`` only then; the ``atexit`` hook writes whether the GC is enabled
#: (it runs at both exits) and the results file's line count at that moment
_PROBE = """
import atexit, gc, os, sys, threading
threading._register_atexit(lambda w=os.write: w(1, b'normal exit\\n'))
def _gc_state(w=os.write):
    w(1, f'gc enabled {gc.isenabled()} frozen {gc.get_freeze_count() > 0}\\n'.encode())
atexit.register(_gc_state)
sys.argv = ['dodgelab'] + sys.argv[1:]
"""
_SCRIPT = _PROBE + "from dodgelab import console_script\nconsole_script()\n"
_MODULE = _PROBE + "import runpy\nrunpy.run_module('dodgelab.cli', run_name='__main__')\n"
_MAIN = ("import sys\nsys.argv = ['dodgelab'] + sys.argv[1:]\n"
         "from dodgelab.cli import main\nmain()\n")


def _run(code: str, *args: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def _lines(path: Path) -> list[dict]:
    return sorted((json.loads(s) for s in path.read_text(encoding="utf-8").splitlines()),
                  key=lambda r: r["key"])


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_successful_sweep_takes_the_fast_exit_with_complete_files(tmp_path: Path,
                                                                    jobs: int) -> None:
    args = ("sweep", LOG, "--planners", "hover,uad", "--jobs", jobs)
    r = _run(_SCRIPT, *args, "--out", tmp_path / "fast")
    assert r.returncode == 0, r.stderr
    assert "normal exit" not in r.stdout  # ended by os._exit
    assert "gc enabled True frozen True" in r.stdout  # resumed (and frozen) after imports
    assert "2 run, 0 already done, 2 in the grid (0 failed)" in r.stdout
    ref = _run(_MAIN, *args, "--out", tmp_path / "ref")  # exits the way Python does
    assert ref.returncode == 0, ref.stderr
    assert _lines(tmp_path / "fast" / "results.jsonl") == _lines(tmp_path / "ref" /
                                                                 "results.jsonl")
    meta = json.loads((tmp_path / "fast" / "sweep.json").read_text(encoding="utf-8"))
    assert meta["tasks"] == 2 and meta["planners"] == ["hover", "uad"]
    assert sorted(p.name for p in (tmp_path / "fast").iterdir()) == sorted(
        p.name for p in (tmp_path / "ref").iterdir())  # nothing left half-written


def test_python_m_dodgelab_cli_runs_the_same_script(tmp_path: Path) -> None:
    """``python -m dodgelab.cli`` runs the one ``dodgelab.cli`` module's script, whose GC
    state the sweep command resumes (a second copy of the module as ``__main__`` would
    have left the GC off for the whole sweep)."""
    r = _run(_MODULE, "sweep", LOG, "--planners", "hover", "--jobs", 1,
             "--out", tmp_path / "m")
    assert r.returncode == 0, r.stderr
    assert "gc enabled True frozen True" in r.stdout and "normal exit" not in r.stdout
    assert len(_lines(tmp_path / "m" / "results.jsonl")) == 1


def test_failed_tasks_keep_the_normal_exit(tmp_path: Path) -> None:
    """A sweep whose task failed (a truncated recording) exits with its documented code
    (9) and one error line, the normal way; its finished lines are kept (resumable)."""
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(LOG.read_bytes()[:5000])
    r = _run(_SCRIPT, "sweep", bad, "--planners", "hover", "--jobs", 1,
             "--out", tmp_path / "out")
    assert r.returncode == 9, r.stderr
    assert "normal exit" in r.stdout
    assert [s for s in r.stderr.splitlines() if s.startswith("error")] == [
        f"error: 1 run(s) failed; their lines in {tmp_path / 'out' / 'results.jsonl'} "
        "carry 'error'"]
    assert _lines(tmp_path / "out" / "results.jsonl")[0]["error"]


def test_bad_input_keeps_the_normal_exit_and_writes_nothing(tmp_path: Path) -> None:
    r = _run(_SCRIPT, "sweep", LOG, "--planners", "nope", "--out", tmp_path / "out")
    assert r.returncode != 0 and "normal exit" in r.stdout
    assert len([s for s in r.stderr.splitlines() if s.strip()]) == 1
    assert not (tmp_path / "out").exists()
