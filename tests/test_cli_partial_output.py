"""Bad input or usage leaves no partial output: a sweep on Dask without the dask extra,
an unreachable scheduler, a bad ``report ablation`` — one line, the documented exit code,
and the output folder is not there afterwards."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from sweepfake import fake_runner

from dodgelab.errors import UsageError
from dodgelab.runner import dask_available

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sample_logs" / "smoke"

#: the CLI's ``main`` with dask and distributed made unimportable (a plain wheel install)
_NO_DASK = """
import sys
sys.modules['dask'] = None
sys.modules['distributed'] = None
sys.argv = ['dodgelab'] + sys.argv[1:]
from dodgelab.cli import main
main()
"""


def _cli(*args: object, code: str | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", code, *map(str, args)] if code else \
        [sys.executable, "-m", "dodgelab.cli", *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def _one_error_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in r.stderr
    return lines[0]


def test_sweep_on_dask_without_the_extra_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "deep" / "sweep"
    r = _cli("sweep", SMOKE, "--param", "uad.alpha=0.5,1", "--planners", "uad", "--out", out,
             "--executor", "dask", "--jobs", "2", code=_NO_DASK)
    assert r.returncode == 2, r.stderr  # a usage error (README's exit-code table)
    line = _one_error_line(r)
    assert "pip install 'dodgelab[dask]'" in line, line
    assert r.stdout == "" and not (tmp_path / "deep").exists()


def test_the_dask_check_imports_nothing() -> None:
    """The check finds the packages (``find_spec``); dask is not imported by it."""
    code = ("import sys\nfrom dodgelab.sweep import dask_installed\n"
            "ok = dask_installed()\n"
            "print(ok, 'dask' in sys.modules, 'distributed' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(dask_available()), "False", "False"]


def test_the_dask_check_sees_a_missing_package(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    from dodgelab.sweep import DASK_MISSING, dask_installed, run_sweep

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "distributed" else real(name, *a))
    assert not dask_installed()
    with pytest.raises(UsageError, match=r"pip install 'dodgelab\[dask\]'") as exc:
        run_sweep([SMOKE / "smoke-0000.mcap"], [], ["hover"], Path("/nonexistent/never"),
                  executor="dask", runner=fake_runner)
    assert str(exc.value) == DASK_MISSING


@pytest.mark.skipif(not dask_available(), reason="dask[distributed] not installed")
def test_an_unreachable_scheduler_leaves_no_new_folder(tmp_path: Path) -> None:
    import dask

    from dodgelab.sweep import run_sweep

    out = tmp_path / "new" / "sweep"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(UsageError, match="Dask scheduler"):
        run_sweep([SMOKE / "smoke-0000.mcap"], [], ["hover"], out, executor="dask",
                  scheduler="tcp://127.0.0.1:9", runner=fake_runner)
    assert not (tmp_path / "new").exists()
    # an existing folder (a sweep to resume) is kept as it was
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("x")
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(UsageError, match="Dask scheduler"):
        run_sweep([SMOKE / "smoke-0000.mcap"], [], ["hover"], out, executor="dask",
                  scheduler="tcp://127.0.0.1:9", runner=fake_runner)
    assert (out / "keep.txt").read_text() == "x"


def test_a_sweep_that_finds_the_folder_busy_leaves_it_to_the_other(tmp_path: Path,
                                                                  monkeypatch) -> None:
    """Two sweeps started at once into a new folder both see it missing; the one that
    loses the lock must not remove what the other (which made the folder) is writing."""
    import fcntl

    import dodgelab.sweep as sw
    from dodgelab.sweep.jsonl import SweepBusyError

    out = tmp_path / "race"
    out.mkdir()
    (out / "sweep.json").write_text("the other sweep's")
    lock = open(out / ".results.lock", "w")  # noqa: SIM115 - the other sweep's lock
    fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    monkeypatch.setattr(sw, "_first_missing", lambda p: p)  # as if missing at our start
    try:
        with pytest.raises(SweepBusyError, match="another sweep is writing there"):
            sw.run_sweep([SMOKE / "smoke-0000.mcap"], ["threat.alpha=1"], ["hover"], out,
                         jobs=1, runner=fake_runner)
    finally:
        lock.close()
    assert (out / ".results.lock").exists()
    assert (out / "sweep.json").read_text() == "the other sweep's"


def test_a_finished_result_keeps_the_folder(tmp_path: Path) -> None:
    """The clean-up is only for a run that wrote no result: a sweep that ran keeps it."""
    from dodgelab.sweep import run_sweep

    out = tmp_path / "s"
    r = run_sweep([SMOKE / "smoke-0000.mcap"], ["threat.alpha=1"], ["hover"], out, jobs=1,
                  runner=fake_runner)
    assert r.ran == 1 and (out / "results.jsonl").stat().st_size > 0


@pytest.mark.parametrize(("args", "code"), [
    (["report", "ablation", "{smoke}/nope.mcap"], 3),
    (["report", "ablation", "{smoke}", "--planners", "bogus"], 2),
    (["report", "ablation", "{smoke}", "--systems", "bogus"], 2),
    (["report", "ablation", "{smoke}", "--set", "threat.alpha=abc"], 8),
    (["report", "ablation", "--from-results", "{tmp}/none.jsonl"], 3),
    (["sweep", "{smoke}", "--param", "uad.nokey=1"], 8),
    (["sweep", "{smoke}", "--executor", "slurm"], 2),
    (["sweep", "{smoke}", "--scheduler", "tcp://127.0.0.1:9"], 2),
])
def test_bad_report_or_sweep_input_writes_nothing(tmp_path: Path, args: list[str],
                                                  code: int) -> None:
    out = tmp_path / "out" / "x"
    r = _cli(*[a.format(smoke=SMOKE, tmp=tmp_path) for a in args], "--out", out)
    assert r.returncode == code, r.stderr
    _one_error_line(r)
    assert not (tmp_path / "out").exists()
