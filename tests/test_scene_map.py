"""The planner's obstacle map comes from the trial metadata (synthetic) or a map file (real)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from dodgelab.config import Config
from dodgelab.errors import ConfigError
from dodgelab.planning.registry import get_planner
from dodgelab.scene_map import config_with_map, load_map_file, map_from_metadata
from dodgelab.synth.record import scenario_record
from dodgelab.synth.scenario import Scenario
from dodgelab.synth.world import plan_trial

# a pillar 0.2 x 0.3 x 4 m beside the UAV, not yawed: its box is centre -/+ half the size
PILLAR = (0.5, 1.0, 2.0, 0.2, 0.3, 4.0, 0.0)


def _metadata(obstacles: tuple = (PILLAR,)) -> dict:
    rec = scenario_record(plan_trial(Scenario(kind="hover", obstacles=obstacles)))
    return json.loads(json.dumps(rec))  # as the reader hands it back (JSON metadata)


def test_map_from_trial_metadata_reaches_the_planner() -> None:
    cfg, src = config_with_map(Config(), _metadata())
    assert src == "metadata"
    (box,) = cfg.planning.obstacles
    np.testing.assert_allclose(box["lo"], [0.4, 0.85, 0.0], atol=1e-12)
    np.testing.assert_allclose(box["hi"], [0.6, 1.15, 4.0], atol=1e-12)
    planner = get_planner("uad", cfg)
    assert len(planner.obstacles) == 1
    assert Config().planning.obstacles == []  # the default config is not modified


def test_no_obstacles_no_metadata_leave_the_config() -> None:
    base = Config()
    for scenario in (None, {}, _metadata(obstacles=())):
        cfg, src = config_with_map(base, scenario)
        assert cfg is base and src == "none"
    assert map_from_metadata({"planner_map": []}) == []


def test_precedence_file_then_config_then_metadata(tmp_path: Path) -> None:
    own = [{"type": "sphere", "center": [1.0, 2.0, 1.5], "radius": 0.3}]
    cfg0 = dataclasses.replace(Config(), planning=dataclasses.replace(
        Config().planning, obstacles=own))
    cfg, src = config_with_map(cfg0, _metadata())
    assert src == "config" and cfg.planning.obstacles == own
    toml = tmp_path / "map.toml"
    toml.write_text('[[obstacles]]\ntype = "box"\nlo = [0, 0, 0]\nhi = [1, 1, 2]\n')
    cfg, src = config_with_map(cfg0, _metadata(), toml)
    assert src == "file"
    assert cfg.planning.obstacles == [{"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 2]}]
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"obstacles": own}))
    assert load_map_file(js) == own


@pytest.mark.parametrize("text, suffix", [
    ('obstacles = "wall"\n', ".toml"),
    ('[[obstacles]]\ntype = "cone"\n', ".toml"),
    ("{not json", ".json"),
])
def test_bad_map_file_is_one_config_error(tmp_path: Path, text: str, suffix: str) -> None:
    p = tmp_path / f"map{suffix}"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_map_file(p)
    assert ei.value.exit_code == 8 and "map file" in str(ei.value)
    with pytest.raises(ConfigError, match="not found"):
        load_map_file(tmp_path / "missing.json")


def test_bad_metadata_map_is_refused() -> None:
    with pytest.raises(ConfigError, match="planner_map"):
        map_from_metadata({"planner_map": [{"type": "box", "lo": [0, 0]}]})


def test_replay_hands_the_metadata_map_to_the_planner(monkeypatch: pytest.MonkeyPatch) -> None:
    """run_replay builds its planner from the trial metadata's map (no --config needed)."""
    import dodgelab.planning.registry as registry
    import dodgelab.sim.replay as replay

    seen: list[list] = []
    real = registry.get_planner

    def spy(name: str, config: Config | None = None):  # noqa: ANN202 - a test double
        seen.append(list((config or Config()).planning.obstacles))
        return real(name, config)

    monkeypatch.setattr(registry, "get_planner", spy)
    monkeypatch.setattr(replay, "_scenario", lambda rec: _metadata())
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"
    replay.run_replay(log, planner="hover")
    assert len(seen) == 1 and len(seen[0]) == 1
    np.testing.assert_allclose(seen[0][0]["lo"], [0.4, 0.85, 0.0], atol=1e-12)
