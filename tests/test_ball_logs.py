"""The baseline's ball perception on the committed smoke logs (ground truth on
``/dodgelab/gt/projectile`` with ``in_flight`` and ``in_view``).

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. Measured on smoke-0000..0002 (3, 4 and 6 m): 2D recall on in-view in-flight
frames 40/44 = 0.91 (misses: the release frames, where the ball is still half in the
hand, and frames as it leaves the image); the synthetic depth drops out on the small
ball (the synth lists it as a stereo-dark surface), so only about two thirds of the
detections get a depth. No box, 3D point or track
before the release (the ball is inside the hand). First confirmed track: none in
smoke-0000 (depth dropouts break the hit streak), 0.27 s after release in smoke-0001,
0.47 s in smoke-0002.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dodgelab.config import BaselineConfig
from dodgelab.log import open_recording
from dodgelab.log.reader import empty_data
from dodgelab.perception.ball import BallPerception


def _logs(repo: Path) -> list[Path]:
    return sorted((repo / "sample_logs" / "smoke").glob("*.mcap"))


def _run(path: Path):
    rec = open_recording(path)
    data = empty_data()
    bp = None
    rows = []
    for f in rec.iter_frames(sink=data, decode_rgb=True):
        bp = bp or BallPerception(BaselineConfig(), rec.t0_ns or f.stamp_ns)
        out = bp.step(f, None)
        rows.append((f, out))
    return rec, data, rows


def test_smoke_logs_no_detection_before_release_and_recall(repo):
    logs = _logs(repo)
    if not logs:
        pytest.skip("sample_logs/smoke/*.mcap not present")
    seen = hit = 0
    for path in logs:
        rec, data, rows = _run(path)
        gt = data.gt
        assert gt.releases and len(gt.projectile_t_ns), f"{path.name}: no ground truth"
        t_rel = min(r["t_ns"] for r in gt.releases)
        for f, out in rows:
            if f.stamp_ns < t_rel:
                assert not out.lifted and not out.tracks and not out.threats, \
                    f"{path.name}: ball reported before release at {out.t:.3f} s"
                continue
            i = int(np.argmin(np.abs(gt.projectile_t_ns - f.stamp_ns)))
            if not (gt.projectile_in_view[i] and gt.projectile_in_flight[i]) \
                    or f.T_world_cam is None or f.camera is None:
                continue
            pc = np.linalg.inv(f.T_world_cam) @ np.r_[gt.projectile_p[i], 1.0]
            u = f.camera.fx * pc[0] / pc[2] + f.camera.cx
            v = f.camera.fy * pc[1] / pc[2] + f.camera.cy
            r = f.camera.fx * 0.0335 / pc[2]
            seen += 1
            hit += any(np.hypot(d.box.center[0] - u, d.box.center[1] - v) <= max(3.0, r + 2)
                       for d in out.detections)
    assert seen >= 20
    assert hit / seen >= 0.85, (hit, seen)
