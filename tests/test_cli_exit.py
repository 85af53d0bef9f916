"""The console script (``dodgelab:console_script``) ends the process without the
interpreter's teardown: what it prints, writes and exits with stay those of a normal
exit (an in-process ``main`` call is the reference)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"

_SCRIPT = """
import sys
sys.argv = ['dodgelab'] + sys.argv[1:]
from dodgelab import console_script
console_script()
raise SystemExit('console_script returned')
"""


#: reports (by a raw write on stdout) when Python's own exit sequence runs: threading's
#: exit hooks run at a normal exit, before ``atexit``
_EXIT_PROBE = ("import os, threading\n"
               "threading._register_atexit(lambda w=os.write: w(1, b'normal exit\\n'))\n")


def _script(*args: object, code: str = _SCRIPT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


#: the reference: the same command line through ``main``, exiting as Python does
_MAIN = """
import sys
sys.argv = ['dodgelab'] + sys.argv[1:]
from dodgelab.cli import main
main()
"""


@pytest.mark.parametrize("args", [("--bogus",), ("replay",), ("info", "no/such.mcap"),
                                  ("replay", LOG, "--planner", "nope"), ("--version",),
                                  ("config", "--json")])
def test_exit_codes_and_output_are_mains(args: tuple) -> None:
    r, ref = _script(*args), _script(*args, code=_MAIN)
    assert (r.returncode, r.stdout, r.stderr) == (ref.returncode, ref.stdout, ref.stderr)
    assert "console_script returned" not in r.stderr


def test_replay_output_is_flushed_and_files_complete(tmp_path: Path) -> None:
    """A replay through the script: its table reaches a pipe, its files equal an
    in-process replay's, and the fast exit was taken (Python's exit sequence did not
    run)."""
    from dodgelab.sim.batch import replay_to_dir

    probe = _EXIT_PROBE + _SCRIPT
    r = _script("replay", LOG, "--no-rerun", "--out", tmp_path / "cli", "--json", code=probe)
    assert r.returncode == 0, r.stderr
    assert '"results"' in r.stdout and r.stdout.rstrip().endswith("}")
    assert "normal exit" not in r.stdout  # ended by os._exit
    replay_to_dir(LOG, tmp_path / "ref", rerun=False)
    for name in ("result.json", "outputs.mcap", "trace.npz"):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def test_normal_exit_while_another_thread_runs() -> None:
    """With a second (non-daemon) thread alive the script exits the normal way: the
    thread is joined and Python's exit sequence runs."""
    code = (_EXIT_PROBE + "import time\n"
            "threading.Thread(target=lambda: (time.sleep(2.0), print('thread done'))).start()\n"
            ) + _SCRIPT
    r = _script("--version", code=code)
    assert r.returncode == 0, r.stderr
    assert sorted(r.stdout.splitlines()[-2:]) == ["normal exit", "thread done"]


def test_a_thread_that_is_stopping_is_waited_for() -> None:
    """A thread that ends within the wait (a progress display told to stop) is joined
    first: its output is kept and the fast exit is still taken."""
    code = (_EXIT_PROBE + "import time\n"
            "threading.Thread(target=lambda: (time.sleep(0.2), print('thread done', flush=True)"
            ")).start()\n") + _SCRIPT
    r = _script("--version", code=code)
    assert r.returncode == 0, r.stderr
    assert "thread done" in r.stdout and "normal exit" not in r.stdout


def test_long_commands_keep_the_normal_exit() -> None:
    """Commands outside FAST_EXIT_COMMANDS (here a usage error of synth) run Python's
    exit sequence; a replay's usage error, --version and --help take the fast one."""
    from dodgelab.cli import _fast_exit_ok

    r = _script("synth", "--bogus", code=_EXIT_PROBE + _SCRIPT)
    assert r.returncode == 2 and "normal exit" in r.stdout
    r = _script("--version", code=_EXIT_PROBE + _SCRIPT)
    assert r.returncode == 0 and "normal exit" not in r.stdout
    assert _fast_exit_ok(["replay", "x.mcap"]) and _fast_exit_ok(["sweep", "--help"])
    assert not _fast_exit_ok(["report", "ablation", "x"]) and not _fast_exit_ok(["synth"])
