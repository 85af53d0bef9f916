"""A Ctrl-C that lands inside a callback from C (numba's LLVM loading cached kernels calls
back into Python) is not lost and prints no traceback: the console script's unraisable
hook hands it back to the main thread."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import ctypes, sys, time
if sys.argv[1] == "hook":
    from dodgelab.cli import _unraisable
    sys.unraisablehook = _unraisable
def boom():
    raise KeyboardInterrupt
cb = ctypes.CFUNCTYPE(None)(boom)
try:
    cb()  # C calls back into Python, which raises: unraisable
    for _ in range(200):
        time.sleep(0.005)
    print("lost")
except KeyboardInterrupt:
    print("interrupted")
"""


@pytest.mark.parametrize("hook", ["hook", "default"])
def test_ctrl_c_inside_a_c_callback_reaches_the_main_thread(hook):
    r = subprocess.run([sys.executable, "-c", SCRIPT, hook], capture_output=True, text=True,
                       timeout=60, check=False)
    if hook == "hook":
        assert r.stdout.strip() == "interrupted"
        assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr
    else:  # the control: without the hook the interrupt is printed and lost
        assert r.stdout.strip() == "lost"
        assert "Exception ignored" in r.stderr


def test_other_unraisables_go_to_the_default_hook(monkeypatch):
    from types import SimpleNamespace

    import dodgelab.cli as cli

    seen = []
    monkeypatch.setattr(sys, "__unraisablehook__", seen.append)
    u = SimpleNamespace(exc_type=ValueError, exc_value=ValueError("x"), exc_traceback=None,
                        err_msg=None, object=None)
    cli._unraisable(u)
    assert seen == [u]
