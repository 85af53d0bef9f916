"""Results that do not depend on the machine: one replay under two BLAS kernels (and two
SIMD levels of numpy and numba) gives the same ``result.json``, byte for byte.

OpenBLAS picks its kernels per CPU at load time; ``OPENBLAS_CORETYPE`` forces one, so two
subprocesses stand in for two machines. The second also cuts numpy's run-time dispatch
to its baseline (``NPY_DISABLE_CPU_FEATURES``) and compiles the numba kernels for a
generic x86-64 (``NUMBA_CPU_NAME=generic``: no AVX, no FMA), so a CPU-dependent
instruction choice anywhere on the replay path would show as well; for the ``lu2022``
baseline, whose detector runs on OpenCV, it also switches off OpenCV's run-time
dispatched SIMD paths (``OPENCV_CPU_DISABLE``). threadpoolctl reports which kernel each
process really got; the test insists they differ.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"

_PROBE = """
import json, sys
import numpy, scipy.linalg  # load both OpenBLAS builds
from threadpoolctl import threadpool_info
print(json.dumps(sorted({i.get("architecture") or "?" for i in threadpool_info()
                         if i.get("internal_api") == "openblas"})))
"""

pytestmark = pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                                reason="OPENBLAS_CORETYPE names x86-64 kernels")


#: OpenCV's dispatched code paths above its SSE3 baseline (unknown/unavailable names only warn)
_CV_OFF = "AVX512F,AVX2,FMA3,FP16,AVX,POPCNT,SSE4.2,SSE4.1"


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("OPENBLAS_", "NPY_DISABLE_CPU", "NUMBA_CPU", "OPENCV_CPU"))}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def _kernels(env: dict[str, str]) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _replay(env: dict[str, str], out: Path, system_args: list[str]) -> bytes:
    subprocess.run([sys.executable, "-m", "dodgelab.cli", "replay", str(LOG), *system_args,
                    "--out", str(out), "--no-rerun", "--jobs", "1"], env=env,
                   capture_output=True, text=True, check=True, timeout=900)
    return (out / "result.json").read_bytes()


@pytest.mark.parametrize("system_args", [["--planner", "uad"], ["--system", "lu2022"]],
                         ids=["papt-uad", "lu2022"])
def test_result_json_is_the_same_under_two_blas_kernels_and_simd_levels(
        tmp_path: Path, system_args: list[str]) -> None:
    pytest.importorskip("threadpoolctl")
    a = _env(OPENBLAS_CORETYPE="Haswell")
    b = _env(OPENBLAS_CORETYPE="Prescott", NPY_DISABLE_CPU_FEATURES="X86_V3",
             NUMBA_CPU_NAME="generic", OPENCV_CPU_DISABLE=_CV_OFF)
    ka, kb = _kernels(a), _kernels(b)
    if ka == kb:
        pytest.skip(f"this OpenBLAS gave the same kernel for both settings ({ka})")
    ra = _replay(a, tmp_path / "a", system_args)
    rb = _replay(b, tmp_path / "b", system_args)
    res = json.loads(ra)
    assert res["d_min_m"] is not None and res["planner_stats"]["evaluations"] > 0  # it planned
    if "lu2022" in system_args:  # the baseline's own perception ran: a confirmed ball track
        assert res["baseline"]["tracks_confirmed"] >= 1
    assert ra == rb, (ka, kb)
