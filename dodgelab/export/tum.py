"""TUM trajectory files (``t x y z qx qy qz qw``), so anyone can check our numbers with evo.

Stamps are written exactly from integer nanoseconds as seconds with 9 decimals. Points
(a tracked wrist, the wrist marker) get the identity quaternion: the comparison is of
positions only (evo's default ``trans_part``). Files are written to a temporary name and
renamed, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dodgelab.types import PoseTrack

IDENTITY_XYZW = (0.0, 0.0, 0.0, 1.0)


def format_stamp(t_ns: int) -> str:
    """Integer nanoseconds as exact decimal seconds with 9 decimals (``-0.000000001`` ok)."""
    t_ns = int(t_ns)
    sign = "-" if t_ns < 0 else ""
    s, ns = divmod(abs(t_ns), 1_000_000_000)
    return f"{sign}{s}.{ns:09d}"


def write_tum(
    path: str | Path, t_ns: np.ndarray, p: np.ndarray, q: np.ndarray | None = None
) -> Path:
    """Write ``t_ns`` (N,) int, ``p`` (N, 3) and ``q`` (N, 4) xyzw (identity if None)."""
    path = Path(path)
    t_ns = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(p, float).reshape(-1, 3)
    if q is None:
        q = np.tile(IDENTITY_XYZW, (len(t_ns), 1))
    q = np.asarray(q, float).reshape(-1, 4)
    if not (len(t_ns) == len(p) == len(q)):
        raise ValueError("t_ns, p and q must have the same length")
    lines = [
        " ".join([format_stamp(t), *(f"{v:.9f}" for v in (*x, *r))])
        for t, x, r in zip(t_ns.tolist(), p.tolist(), q.tolist(), strict=True)
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM file: stamps (N,) float seconds, ``p`` (N, 3), ``q`` (N, 4) xyzw."""
    rows = [ln.split() for ln in Path(path).read_text(encoding="utf-8").splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")]
    a = np.array(rows, dtype=float).reshape(-1, 8)
    return a[:, 0], a[:, 1:4], a[:, 4:8]


def export_tracking(
    out_dir: str | Path, est_t_ns: np.ndarray, est_p: np.ndarray, reference: PoseTrack
) -> tuple[Path, Path]:
    """Write ``estimate.tum`` (tracked joint) and ``reference.tum`` (mocap marker) in ``out_dir``.

    Check with: ``evo_ape tum reference.tum estimate.tum`` (add ``-a`` for SE(3) alignment,
    ``--t_max_diff``/``--t_offset`` as used by ``dodgelab metrics``).
    """
    out = Path(out_dir)
    est = write_tum(out / "estimate.tum", est_t_ns, est_p)
    ref = write_tum(out / "reference.tum", reference.t_ns, reference.p)
    return est, ref
