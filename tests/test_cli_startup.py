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
# a new function calling a loaded kernel links the kernel's module, parsed only now
from dodgelab.planning import kernels
lib = kernels.tau_to_T.overloads[kernels.tau_to_T.signatures[0]].library
print('pending' if '_dodgelab_linking_bitcode' in lib.__dict__ else 'parsed')

@numba.njit(cache=False)
def twice(a):
    return kernels.tau_to_T(a) * 2.0

x = np.linspace(-3.0, 3.0, 13)
assert np.array_equal(twice(x), kernels.tau_to_T(x) * 2.0)
print('pending' if '_dodgelab_linking_bitcode' in lib.__dict__ else 'linked')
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
    assert r.stdout.split()[-4:] == ["deferred", "compiled", "pending", "linked"], r.stdout
    replay_to_dir(Path(log), tmp_path / "ref", rerun=False)
    for name in ("result.json", "outputs.mcap", "trace.npz"):
        assert (tmp_path / "cli1" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def test_elf_symbols_are_the_linking_modules_symbols(tmp_path: Path) -> None:
    """The names the command's cache loads take from a kernel's object code (its ELF
    symbol table) are the names its cached LLVM module defines — what numba's own load
    reads from that module — for every cached kernel of a replay; anything that is not
    an ELF object gives None (the load then goes numba's way)."""
    import llvmlite.binding as ll
    from numba.core.registry import CPUDispatcher

    from dodgelab import detlinalg, elf_defined_symbols
    from dodgelab.log import pngdecode
    from dodgelab.planning import kernels
    from dodgelab.sim.batch import replay_to_dir
    from dodgelab.threat import ivory

    replay_to_dir(ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap", tmp_path, rerun=False)
    seen = set()
    for mod in (kernels, detlinalg, pngdecode, ivory):
        for name, d in vars(mod).items():
            if not isinstance(d, CPUDispatcher) or d._cache is None:
                continue
            cf = d._cache._cache_file
            for data_name in cf._load_index().values():
                lib_name, kind, (obj, bitcode) = cf._load_data(data_name)[0]
                assert kind == "object", (name, kind)
                m = ll.parse_bitcode(bitcode)
                want = {g.name for gs in (m.functions, m.global_variables) for g in gs
                        if not g.is_declaration}
                assert elf_defined_symbols(obj) == want, name
                assert elf_defined_symbols(obj[:len(obj) // 3]) in (None, want), name
                seen.add(name)
    # the replay's kernels, each from its own cache
    assert {"uad_lbfgs", "uad_eval", "escape_choice", "minco_set", "_svd_wide", "_inv",
            "_unfilter2", "_min_margin"} <= seen, seen
    for junk in (b"", b"\x7fELF", b"\x7fELF\x01\x01" + bytes(60), b"\xcf\xfa\xed\xfe" + bytes(60)):
        assert elf_defined_symbols(junk) is None
