"""The committed sample logs: all eight roles, every message decodes, within budget."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dodgelab.log import ROLES

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
SMOKE = sorted((SAMPLES / "smoke").glob("*.mcap"))


def test_budget_and_count():
    files = [*SMOKE, SAMPLES / "tracking.mcap"]
    assert 3 <= len(SMOKE) <= 5
    assert sum(f.stat().st_size for f in files) <= 25_000_000


@pytest.mark.parametrize("log", SMOKE, ids=lambda p: p.stem)
def test_info_json_finds_all_eight_roles(log):
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "info", str(log), "--json",
                        "--check"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(ROLES) <= set(d["roles"]), d["roles"]
    assert d["duration_s"] > 2.0
    assert all(c["failed"] == 0 and c["decoded"] > 0 for c in d["check"].values())
    assert 0.3 < d["images"]["depth"]["valid_fraction"] < 1.0
    assert d["images"]["rgb"]["sizes"] == ["640x480"]


def test_tracking_log_has_wrist_and_ten_seconds():
    from dodgelab.log import open_recording
    from dodgelab.log.inspect import info

    res = info(open_recording(SAMPLES / "tracking.mcap"))
    assert res["duration_s"] >= 10.0
    assert {"rgb", "depth", "camera_info", "tf_static", "uav", "wrist", "keypoints"} <= \
        set(res["roles"])


@pytest.mark.parametrize("log", SMOKE, ids=lambda p: p.stem)
def test_every_message_decodes_with_anyreader_and_mcap_ros2(log):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    with AnyReader([log]) as ar:
        n_rb = sum(1 for c, _t, raw in ar.messages() if ar.deserialize(raw, c.msgtype) is not None)
    with open(log, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        n_mc = sum(1 for _s, _c, _m, ros in r.iter_decoded_messages() if ros is not None)
    assert n_rb == n_mc > 1000
