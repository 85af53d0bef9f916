"""TUM export, and our RMSE against evo's APE on the exported files."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.export.tum import export_tracking, format_stamp, read_tum, write_tum
from dodgelab.metrics.tracking import tracking_errors
from dodgelab.types import PoseTrack

RNG = np.random.default_rng(5)
T0 = 1_700_000_123_456_789_012


def test_format_stamp_exact():
    assert format_stamp(T0) == "1700000123.456789012"
    assert format_stamp(5) == "0.000000005"
    assert format_stamp(-1_500_000_000) == "-1.500000000"


def test_write_read_roundtrip(tmp_path):
    t = T0 + np.arange(5) * 33_333_333
    p = RNG.normal(size=(5, 3))
    path = write_tum(tmp_path / "sub" / "x.tum", t, p)
    lines = path.read_text().splitlines()
    assert len(lines) == 5 and len(lines[0].split()) == 8
    assert lines[1].split()[0] == "1700000123.490122345"
    assert lines[0].split()[4:] == ["0.000000000"] * 3 + ["1.000000000"]
    ts, pp, q = read_tum(path)
    np.testing.assert_allclose(pp, p, atol=1e-9)
    np.testing.assert_allclose(ts, t * 1e-9)
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary left behind


def _trajectories():
    t_ref = T0 + np.round(np.arange(0, 6, 1 / 120) * 1e9).astype(np.int64)
    s = (t_ref - T0) * 1e-9
    p_ref = np.stack([np.sin(s), np.cos(1.3 * s), 1 + 0.2 * s], axis=1)
    t_est = T0 + np.round((np.arange(0.0031, 6, 1 / 30) + RNG.normal(0, 5e-4, 180)) * 1e9)
    t_est = np.sort(t_est.astype(np.int64))
    se = (t_est - T0) * 1e-9
    p_est = np.stack([np.sin(se), np.cos(1.3 * se), 1 + 0.2 * se], axis=1)
    p_est += RNG.normal(0, 0.02, p_est.shape) + [0.0, 0.0, 0.02]
    return t_ref, p_ref, t_est, p_est


@pytest.mark.parametrize("align", ["none", "se3"])
def test_rmse_matches_evo_ape(tmp_path, align):
    pytest.importorskip("evo")
    from evo.core import metrics, sync
    from evo.tools import file_interface

    t_ref, p_ref, t_est, p_est = _trajectories()
    ref = PoseTrack("wrist", t_ref, p_ref, np.tile([0, 0, 0, 1.0], (len(t_ref), 1)))
    est_path, ref_path = export_tracking(tmp_path, t_est, p_est, ref)

    tr = file_interface.read_tum_trajectory_file(str(ref_path))
    te = file_interface.read_tum_trajectory_file(str(est_path))
    tr, te = sync.associate_trajectories(tr, te, max_diff=0.01, offset_2=0.0)
    if align == "se3":
        te.align(tr, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((tr, te))
    evo_rmse = ape.get_statistic(metrics.StatisticsType.rmse)
    evo_max = ape.get_statistic(metrics.StatisticsType.max)

    ours = tracking_errors((t_ref - T0) * 1e-9, p_ref, (t_est - T0) * 1e-9, p_est, align=align)
    assert ours["pairs"] == te.num_poses
    assert ours["position"]["rmse_m"] == pytest.approx(evo_rmse, abs=1e-6)
    assert ours["position"]["max_m"] == pytest.approx(evo_max, abs=1e-6)
