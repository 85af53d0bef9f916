"""The baseline's acceptance figures on generated logs: a four-throw smoke-type suite at
3-5 m (hover and flight, the ``baseline35`` recipe; test seed 101, neither its tuning nor
its held-out seed) is synthesised, then its detector, tracks and 3D error are checked
against the synthetic ground truth (the rendered ball and its mocap track).

Reimplemented from the published description; detector replaced by a colour-and-shape
detector. The acceptance figures proper (>= 80 % of throws with a confirmed true track
within 0.15 s of the release, recall >= 0.9 on frames with >= 50 % of the ball visible,
median 3D error <= 0.1 m at 4 m) are measured on the 12-throw held-out suite (README);
this test guards them on four throws: recall >= 0.9, three of the four throws confirmed
in time and every one confirmed, median error <= 0.1 m.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dodgelab.bench.baseline import characterise_detector
from dodgelab.config import BaselineConfig
from dodgelab.log import open_recording
from dodgelab.log.reader import empty_data
from dodgelab.perception.ball import BallPerception
from dodgelab.synth.suites import synth_suite

_SAMPLE = {"distance_m": {"uniform": [3.0, 5.0]}, "angle_deg": {"uniform": [-25, 25]},
           "speed_band": {"choice": ["low", "med", "high"]},
           "motion": {"choice": ["overhand", "underhand", "sidearm_rl", "sidearm_lr"]},
           "hand": {"choice": ["right", "right", "left"]}}
SUITE = {"name": "balltest", "description": "four baseline35-type throws for a test",
         "defaults": {"duration_s": 2.5, "transport": "compressed", "thrower": "default",
                      "projectile": "tennis_ball"},
         "groups": [{"name": "hover", "repeat": 2, "set": {"kind": "hover"}, "sample": _SAMPLE},
                    {"name": "flight", "repeat": 2, "set": {"kind": "flight"},
                     "sample": {**_SAMPLE, "uav_speed_mps": {"uniform": [0.5, 2.0]}}}]}
SEED = 101
TRUE_M = 0.3  # scoring.true_detection_m


@pytest.fixture(scope="module")
def suite_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("balltest")
    (d / "balltest.json").write_text(json.dumps(SUITE), encoding="utf-8")
    synth_suite(d / "balltest.json", SEED, d / "logs")
    return d


def test_detector_recall_on_frames_with_half_the_ball_visible(suite_dir: Path) -> None:
    rows = characterise_detector(suite_dir / "balltest.json", SEED, suite_dir / "logs")
    vis50 = [r for r in rows if r["frac"] >= 0.5]
    assert len(vis50) >= 40
    assert sum(r["hit"] for r in vis50) / len(vis50) >= 0.9


def _track_figures(path: Path) -> tuple[float | None, list[tuple[float, float]]]:
    """(first confirmed true track after the release (s), [(camera distance, 3D error)])."""
    rec = open_recording(path)
    data = empty_data()
    bp = None
    rows = []
    for f in rec.iter_frames(sink=data, decode_rgb=True):
        bp = bp or BallPerception(BaselineConfig(), rec.t0_ns or f.stamp_ns)
        cam = None if f.T_world_cam is None else f.T_world_cam[:3, 3].copy()
        rows.append((f.stamp_ns, cam, bp.step(f, None).tracks))
    gt = data.gt  # complete once the whole log is read
    assert gt.releases and len(gt.projectile_t_ns), f"{path.name}: no ground truth"
    t_rel = min(r["t_ns"] for r in gt.releases)
    first, errs = None, []
    for stamp, cam, tracks in rows:
        ball = gt.projectile_p[int(np.argmin(np.abs(gt.projectile_t_ns - stamp)))]
        for tk in tracks:
            e = float(np.linalg.norm(tk.p - ball))
            if e <= TRUE_M and stamp >= t_rel and cam is not None:
                if first is None:
                    first = (stamp - t_rel) * 1e-9
                errs.append((float(np.linalg.norm(ball - cam)), e))
    return first, errs


def test_confirmed_true_track_soon_after_release_and_its_3d_error(suite_dir: Path) -> None:
    firsts, errs = [], []
    for path in sorted((suite_dir / "logs").glob("*.mcap")):
        first, e = _track_figures(path)
        firsts.append(first)
        errs += e
    assert all(f is not None for f in firsts), firsts  # every throw gets a true track
    assert sum(f <= 0.15 for f in firsts) >= 3, firsts
    near4 = [e for d, e in errs if 3.0 <= d < 5.0]
    assert near4 and float(np.median(near4)) <= 0.1, near4
    assert float(np.median([e for _, e in errs])) <= 0.1
