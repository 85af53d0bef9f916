"""Config: every parameter has a provenance; bad files give one clear line."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest
from cliout import message_lines

from dodgelab.config import PAPER, Config, describe, load_config
from dodgelab.errors import ConfigError


def test_every_parameter_has_provenance_and_reason():
    rows = describe()
    assert len(rows) > 80
    for r in rows:
        assert r["provenance"] in ("paper", "assumed"), r["name"]
        assert len(r["why"]) > 10, r["name"]


def test_paper_values_are_the_papers():
    c = Config()
    p = {r["name"]: r for r in describe(c)}
    for name, value in [("planning.w_s", 10.0), ("planning.w_o", 10.0), ("planning.w_f", 10.0),
                        ("planning.w_t", 0.5), ("planning.w_d", 20.0), ("planning.w_v", 5.8),
                        ("planning.horizon_s", 4.0), ("scoring.collision_distance_m", 0.4)]:
        assert p[name]["value"] == value and p[name]["provenance"] == PAPER


def test_toml_and_set_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[threat]\nalpha = 2\n[log.topics]\nuav = '/x/pose'\n")
    c = load_config(f, ["threat.beta=0.7", 'sim.latency="measured"'])
    assert c.threat.alpha == 2.0 and isinstance(c.threat.alpha, float)
    assert c.threat.beta == 0.7 and c.sim.latency == "measured"
    assert c.log.topics == {"uav": "/x/pose"}
    assert c.hash() != Config().hash() and len(c.hash()) == 16
    assert Config().hash() == Config().hash()


@pytest.mark.parametrize("text,msg", [
    ("[threat]\nalpah = 1\n", "unknown key threat.alpah"),
    ("[thread]\nalpha = 1\n", "unknown section"),
    ("[threat]\nalpha = 'big'\n", "expected a number"),
    ("[planning]\npieces = 2.5\n", "expected an integer"),
    ("[threat\nalpha = 1\n", "not valid TOML"),
])
def test_malformed_config_one_clear_line(tmp_path, text, msg):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=msg):
        load_config(f)
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "config", "--config", str(f)],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 8 and "Traceback" not in r.stderr
    assert len(message_lines(r.stderr)) == 1


def test_missing_config_file():
    with pytest.raises(ConfigError, match="not found"):
        load_config("/nonexistent/c.toml")


def test_cli_config_json():
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "config", "--json", "--set",
                        "threat.alpha=1.5"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    vals = {p["name"]: p["value"] for p in d["parameters"]}
    assert vals["threat.alpha"] == 1.5
    assert d["config_hash"] == dataclasses.replace(
        Config(), threat=dataclasses.replace(Config().threat, alpha=1.5)).hash()
