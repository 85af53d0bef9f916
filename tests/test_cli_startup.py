"""Start-up: the lean ``info`` path imports neither numpy.ma, scipy nor numba, and its
numpy-free median is ``np.median``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from dodgelab.log.inspect import median

ROOT = Path(__file__).resolve().parents[1]


def test_median_is_numpys() -> None:
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 5, 10, 11, 1000, 1001):
        ints = rng.integers(1_700_000_000_000_000_000, 1_700_000_100_000_000_000, n)
        diffs = rng.integers(-40_000_000, 40_000_000, n)
        floats = rng.normal(33e6, 5e6, n)
        for a in (ints, diffs, floats, np.diff(np.sort(ints)).astype(float) if n > 1 else floats):
            got, ref = median(a), float(np.median(a))
            assert got == ref and type(got) is float, (n, got, ref)


def test_info_imports_no_heavy_module() -> None:
    code = ("import sys\nfrom dodgelab.cli import main\n"
            "sys.argv = ['dodgelab', 'info', 'sample_logs/smoke/smoke-0000.mcap']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "bad = [m for m in ('numpy.ma', 'scipy', 'numba', 'pydantic', 'cv2', 'rerun')\n"
            "       if m in sys.modules]\n"
            "assert not bad, bad\n"
            "import os\nprint(os.environ.get('OPENBLAS_NUM_THREADS'))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS",
                                                            "OMP_NUM_THREADS")}
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "1"  # info starts BLAS with one thread
    env["OPENBLAS_NUM_THREADS"] = "2"  # ... unless the environment says otherwise
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0 and r.stdout.strip().splitlines()[-1] == "2", r.stderr


_NUMBA_FIRST_CALL = """
import sys
{setup}
import numba
import numpy as np

@numba.njit(cache=False)
def total(a):
    s = 0.0
    for x in a:
        s += x
    return s

assert total(np.arange(4.0)) == 6.0
print(sorted(m for m in ('scipy.linalg', 'cffi', 'numpy.f2py') if m in sys.modules))
import scipy.linalg
assert scipy.linalg.det(np.eye(2)) == 1.0
"""


def _first_call(setup: str) -> str:
    r = subprocess.run([sys.executable, "-c", _NUMBA_FIRST_CALL.format(setup=setup)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_numba_first_call_skips_the_blas_and_cffi_probes() -> None:
    """With the skip, numba's first call loads neither scipy.linalg nor cffi (which
    scipy.linalg still imports afterwards); without it, it does (the check can fail)."""
    got = _first_call("from dodgelab import skip_numba_blas_probe; skip_numba_blas_probe()")
    assert got == "[]", got
    assert "scipy.linalg" in _first_call("")
