"""The ``sweep_throughput`` benchmark's local half: each side is the whole command
started as the console script starts, run in interleaved pairs; a side's figure is its
fastest run, and the ratio is the two figures' quotient."""

from __future__ import annotations

from pathlib import Path

from dodgelab.bench import BenchContext
from dodgelab.bench.sweep import CONSOLE, _local_commands, _rep_recordings

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "smoke" / "smoke-0000.mcap"


def test_local_commands_take_the_fastest_of_interleaved_pairs(tmp_path: Path) -> None:
    ctx = BenchContext(sample_logs=ROOT / "sample_logs", scratch=tmp_path)
    got = _local_commands(ctx, [LOG], ["--planners", "hover"], "t", pairs=2)
    assert got["t_tasks"] == 1
    for jobs in (1, 2):
        walls = got[f"t_walls_s_{jobs}w"]
        assert len(walls) == 2
        assert abs(got[f"t_wall_s_{jobs}w"] - min(walls)) < 1e-3
        assert got[f"t_cpu_s_{jobs}w"] > 0.2  # the whole process: imports included
    assert got["t_ratio_2w_1w"] == got["t_wall_s_1w"] / got["t_wall_s_2w"]
    assert not any(p.name.startswith("sweep-t-") for p in tmp_path.iterdir())  # cleaned
    assert "console_script()" in CONSOLE


def test_rep_recordings_are_distinct_names_of_the_same_bytes(tmp_path: Path) -> None:
    ctx = BenchContext(sample_logs=ROOT / "sample_logs", scratch=tmp_path)
    made = _rep_recordings(ctx, [LOG], 3, "links")
    assert [p.name for p in made] == [f"smoke-0000-c{k}.mcap" for k in range(3)]
    assert all(p.read_bytes() == LOG.read_bytes() for p in made)
