"""Start-up: the lean ``info`` path imports neither numpy.ma, scipy nor numba, and its
numpy-free median is ``np.median``."""

from __future__ import annotations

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
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
