"""The baseline's ball perception on the committed smoke logs (ground truth on
``/dodgelab/gt/projectile`` with ``in_flight`` and ``in_view``).

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. Measured on smoke-0000..0002 (3, 4 and 6 m): 2D recall on in-view in-flight
frames >= 0.85 (misses: the release frames, where the ball is still half in the hand,
and frames as it leaves the image); the synthetic depth drops out on the small ball
(the synth lists it as a stereo-dark surface), so only about two thirds of the
detections get a depth. The synthetic ball sits inside the hand until the release, so
nothing can see it there. First confirmed track 0.142, 0.104 and 0.173 s after the
release on the sample logs of the calibrated world since a box without depth may start a
bearing-only track (before: 0.175, 0.138 and 0.173 s; on the earlier logs 0.108, 0.104 and
0.206 s); no confirmed track away from the ball, one stray 3D point in 225 frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dodgelab.config import BaselineConfig
from dodgelab.log import open_recording
from dodgelab.log.reader import empty_data
from dodgelab.perception.ball import BallPerception

#: measured first confirmed track after the release (module doc), asserted with a frame
#: of slack
FIRST_TRACK_MAX_S = {"smoke-0000": 0.175, "smoke-0001": 0.14, "smoke-0002": 0.21}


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
    seen = hit = stray = frames = 0
    for path in logs:
        rec, data, rows = _run(path)
        gt = data.gt
        assert gt.releases and len(gt.projectile_t_ns), f"{path.name}: no ground truth"
        t_rel = min(r["t_ns"] for r in gt.releases)
        first_true = None
        for f, out in rows:
            i = int(np.argmin(np.abs(gt.projectile_t_ns - f.stamp_ns)))
            # in the hand or in flight, every confirmed track is the ball (ground truth
            # holds the ball's position in the hand too); stray 3D points are rare
            for t in out.tracks:
                assert np.linalg.norm(t.p - gt.projectile_p[i]) < 0.3, \
                    f"{path.name}: a confirmed track away from the ball at {out.t:.3f} s"
            stray += sum(np.linalg.norm(d.p_world - gt.projectile_p[i]) >= 0.3
                         for d in out.lifted)
            frames += 1
            if out.tracks and first_true is None and f.stamp_ns >= t_rel:
                first_true = (f.stamp_ns - t_rel) * 1e-9
            if f.stamp_ns < t_rel:
                continue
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
        assert first_true is not None and first_true <= FIRST_TRACK_MAX_S[path.stem], \
            (path.name, first_true)
    assert seen >= 20
    assert hit / seen >= 0.85, (hit, seen)
    assert stray / frames < 0.03, (stray, frames)


def test_no_confirmed_track_on_the_no_throw_log(repo):
    """sample_logs/tracking.mcap: 10.5 s of free arm motion and no ball in the scene."""
    path = repo / "sample_logs" / "tracking.mcap"
    if not path.is_file():
        pytest.skip("sample_logs/tracking.mcap not present")
    _rec, _data, rows = _run(path)
    assert len(rows) > 300
    assert not any(out.tracks or out.threats for _f, out in rows)
