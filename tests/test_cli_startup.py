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


_DEFERRED_REPLAY = """
import sys
from dodgelab.cli import main
sys.argv = ['dodgelab', 'replay', {log!r}, '--no-rerun', '--out', {out!r}]
try:
    main()
except SystemExit as e:
    assert e.code in (0, None), e.code
print('arraymath' if 'numba.np.arraymath' in sys.modules else 'deferred')
# a real compile after the deferred cache loads sees every registration
import numba
import numpy as np

@numba.njit(cache=False)
def f(a):
    d = {{}}
    d[3] = np.sqrt(a.sum())
    return d[3] + np.mean(a) + len(str(7))

assert f(np.arange(4.0)) == np.sqrt(6.0) + 1.5 + 1
print('compiled')
"""


def test_cached_kernels_load_without_numba_registries(tmp_path: Path) -> None:
    """The command loads its cached kernels without numba's registries (none of its
    ~70 implementation modules, e.g. numba.np.arraymath, is imported), writes the same
    bytes as a replay in this process (registries loaded), and compiling afterwards still
    works. The first run fills the kernel cache should this checkout have none yet."""
    from dodgelab.sim.batch import replay_to_dir

    log = str(ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap")
    for i in range(2):
        r = subprocess.run([sys.executable, "-c", _DEFERRED_REPLAY.format(
            log=log, out=str(tmp_path / f"cli{i}"))], cwd=ROOT, capture_output=True,
            text=True, timeout=600)
        assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["deferred", "compiled"], r.stdout
    replay_to_dir(Path(log), tmp_path / "ref", rerun=False)
    for name in ("result.json", "outputs.mcap", "trace.npz"):
        assert (tmp_path / "cli1" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()
