"""Degenerate content is exit 7 naming the topic and the first bad message's time;
bad configs, suites and scenarios are exit 8 before any work, and nothing is written."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import bagfactory as bf
import numpy as np
import pytest
from cliout import message_lines

from dodgelab.errors import ConfigError, EncodingError
from dodgelab.log import open_recording
from dodgelab.log.msgs import MsgFactory
from dodgelab.log.writer import McapBagWriter
from dodgelab.types import CameraModel

F = MsgFactory()


def _cli(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dodgelab.cli", *map(str, args)],
                          capture_output=True, text=True, check=False)


def _bag(path: Path, edit=None, **kw) -> Path:
    """A bagfactory bag whose messages pass through ``edit(topic, msg, t) -> msg | None``."""
    with McapBagWriter(path) as w:
        for topic, ty, t, msg in bf.messages(**kw):
            m = edit(topic, msg, t) if edit else msg
            if m is not None:
                w.write(topic, ty, m, t)
    return path


def _replay_fails(p: Path, tmp_path: Path, code: int, *needles: str) -> str:
    out = tmp_path / "out"
    r = _cli("replay", p, "--out", out, "--no-rerun")
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr and len(message_lines(r.stderr)) == 1
    for n in needles:
        assert n in r.stderr, r.stderr
    assert not out.exists()
    return r.stderr


@pytest.mark.parametrize("K", [np.zeros((3, 3)), np.full((3, 3), np.nan)])
def test_camera_info_without_intrinsics_is_exit_7_with_its_time(tmp_path, K):
    def edit(topic, msg, t):
        if topic.endswith("camera_info"):
            return F.camera_info(t, CameraModel(bf.W, bf.H, K))
        return msg

    p = _bag(tmp_path / "k.mcap", edit)
    err = _replay_fails(p, tmp_path, 7, "/camera/camera/color/camera_info",
                        "first bad message", "CameraInfo")
    t0 = (bf.T0 + 10_000_000) * 1e-9
    assert f"{t0:.6f}" in err


def test_nan_mount_is_exit_7(tmp_path):
    def edit(topic, msg, t):
        if topic == "/tf_static":
            return F.tf_message([F.transform_stamped(t, "uav", "camera_color_optical_frame",
                                                     np.array([np.nan, 0, 0]), bf.q_uav_cam())])
        return msg

    _replay_fails(_bag(tmp_path / "tf.mcap", edit), tmp_path, 7, "/tf_static", "NaN")


def test_all_nan_uav_poses_is_exit_7_some_are_a_counted_gap(tmp_path):
    def all_nan(topic, msg, t):
        if topic == "/vrpn_mocap/uav/pose":
            return F.pose_stamped(t, "world", np.full(3, np.nan), np.array([0, 0, 0, 1.0]))
        return msg

    _replay_fails(_bag(tmp_path / "nan.mcap", all_nan), tmp_path, 7,
                  "/vrpn_mocap/uav/pose", "first bad message")
    k = {"n": 0}

    def some(topic, msg, t):
        if topic == "/vrpn_mocap/uav/pose":
            k["n"] += 1
            if k["n"] % 7 == 0:
                return F.pose_stamped(t, "world", np.array([1.0, 2, 3]), np.zeros(4))
        return msg

    data = open_recording(_bag(tmp_path / "some.mcap", some)).read()
    bad = data.stats["nonfinite_poses"]["uav"]
    assert bad["count"] == k["n"] // 7
    assert np.all(np.isfinite(data.tracks["uav"].p))
    assert len(data.tracks["uav"]) == k["n"] - bad["count"]


def test_empty_depth_topic_is_exit_7(tmp_path):
    topic = "/camera/camera/aligned_depth_to_color/image_raw"
    p2 = tmp_path / "e2.mcap"
    with McapBagWriter(p2) as w:  # the depth channel exists but holds nothing
        w.channel(topic, "sensor_msgs/msg/Image")
        for tp, ty, t, msg in bf.messages():
            if tp != topic:
                w.write(tp, ty, msg, t)
    _replay_fails(p2, tmp_path, 7, topic, "holds no messages")


def test_image_smaller_than_its_size_is_exit_7_with_its_time(tmp_path):
    def edit(topic, msg, t):
        if topic.endswith("aligned_depth_to_color/image_raw") and t > bf.T0 + 100_000_000:
            msg.data = msg.data[: len(msg.data) // 2]
        return msg

    err = _replay_fails(_bag(tmp_path / "s.mcap", edit), tmp_path, 7,
                        "inconsistent", "first bad message")
    assert "header stamp" in err or "log time" in err


@pytest.mark.parametrize("decode_rgb", [True, False])
def test_compressed_colour_not_aligned_to_depth_is_exit_7_either_way(tmp_path, decode_rgb):
    import cv2

    def edit(topic, msg, t):
        if topic.endswith("/color/image_raw/compressed"):
            big = cv2.resize(bf.color_frame(0), (bf.W * 2, bf.H * 2))
            return F.compressed_image(t, "camera_color_optical_frame", big, "jpeg")
        return msg

    p = _bag(tmp_path / "a.mcap", edit, compressed="jpeg")
    with pytest.raises(EncodingError, match="aligned") as ei:
        open_recording(p).read(decode_rgb=decode_rgb)
    assert "first bad message" in str(ei.value)


# -- configs, suites, scenarios ------------------------------------------------------------

@pytest.mark.parametrize("setting,match", [
    ("synth.mocap_rate_hz=1e7", "beyond"), ("sim.uav_lag_s=0", "> 0"),
    ("perception.depth_window_px=100000", "beyond"), ("sim.latency='fast'", "use one of"),
    ("threat.alpha=nan", "finite"), ("synth.mocap_dropout=1.5", "fraction"),
    ("log.tf_static_wait_ms=-5", "> 0"), ("planning.pieces='five'", "integer"),
    ("scoring.collision_distance_m=-0.4", "> 0"),
])
def test_absurd_config_values_are_exit_8_and_write_nothing(tmp_path, setting, match):
    toml = tmp_path / "c.toml"
    sec, kv = setting.split(".", 1)
    key, val = kv.split("=", 1)
    toml.write_text(f"[{sec}]\n{key} = {val}\n")
    out = tmp_path / "out"
    r = _cli("replay", bf.write_mcap(tmp_path / "a.mcap"), "--config", toml, "--out", out)
    assert r.returncode == 8 and match in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_every_default_passes_the_checks():
    from dodgelab.config import Config, check_values

    check_values(Config())


def _scenario(tmp_path: Path, **over) -> Path:
    base = {"trial_id": "ok", "kind": "hover", "distance_m": 3.0, "speed_band": "med",
            "duration_s": 2.5}
    base.update(over)
    lines = []
    for k, v in base.items():
        lines.append(f"{k} = {json.dumps(v) if isinstance(v, str) else v}")
    p = tmp_path / "scn.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("over,match", [
    ({"trial_id": "../escaped"}, "trial_id"), ({"trial_id": "/tmp/abs"}, "trial_id"),
    ({"transport": "carrier-pigeon"}, "transport"), ({"angle_deg": "nan"}, ""),
    ({"distance_m": "inf"}, ""), ({"gust_mps": -3.0}, "gust"),
])
def test_bad_scenarios_are_exit_8_and_write_nothing(tmp_path, over, match):
    over = {k: (float(v) if v in ("nan", "inf") else v) for k, v in over.items()}
    p = _scenario(tmp_path, **over)
    out = tmp_path / "out"
    r = _cli("synth", "--scenario", p, "--out", out)
    assert r.returncode == 8, r.stderr
    assert match in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and not (tmp_path / "escaped.mcap").exists()


def test_suite_index_with_a_path_traversing_trial_id_is_exit_8(tmp_path):
    import shutil

    d = tmp_path / "suite"
    d.mkdir()
    shutil.copy(bf.write_mcap(tmp_path / "a.mcap"), d / "a.mcap")
    for tid in ("../evil", "/abs/evil", ".."):
        (d / "suite.json").write_text(json.dumps(
            {"suite": "x", "trials": [{"trial_id": tid, "file": "a.mcap"}]}))
        out = tmp_path / "out" / "inner"
        r = _cli("replay", d, "--out", out, "--no-rerun")
        assert r.returncode == 8 and "trial_id" in r.stderr, r.stderr
        assert not (tmp_path / "out").exists() and not (tmp_path / "evil").exists()


def test_suite_synth_config_is_checked_like_a_config(tmp_path):
    from dodgelab.synth.suites import synth_config

    with pytest.raises(ConfigError, match="beyond"):
        synth_config({"name": "x", "synth_config": {"mocap_rate_hz": 1e7}})
    with pytest.raises(ConfigError, match="expected a number"):
        synth_config({"name": "x", "synth_config": {"mocap_rate_hz": "fast"}})
    with pytest.raises(ConfigError, match="nope"):
        synth_config({"name": "x", "synth_config": {"nope": 1}})


def test_unknown_transport_option_is_a_usage_error(tmp_path):
    r = _cli("synth", "--suite", "smoke", "--transport", "carrier", "--out", tmp_path / "o")
    assert r.returncode == 2 and not (tmp_path / "o").exists()


def test_metrics_json_writes_null_never_nan():
    from dodgelab.cli import _no_nan

    res = {"a": math.nan, "b": [1.0, math.inf, np.float64("nan")], "c": np.array([np.nan, 2]),
           "d": {"e": -math.inf, "f": "x", "g": None, "h": True}}
    text = json.dumps(_no_nan(res), allow_nan=False)
    back = json.loads(text)
    assert back == {"a": None, "b": [1.0, None, None], "c": [None, 2.0],
                    "d": {"e": None, "f": "x", "g": None, "h": True}}


def test_info_flags_a_mocap_gap_over_the_limit(tmp_path):
    from dodgelab.log.inspect import info

    gap = (bf.T0 + 100_000_000, bf.T0 + 300_000_000)  # 200 ms without UAV poses

    def edit(topic, msg, t):
        return None if topic == "/vrpn_mocap/uav/pose" and gap[0] < t < gap[1] else msg

    p = _bag(tmp_path / "g.mcap", edit)
    g = info(open_recording(p))["gaps"]
    assert g["uav"]["over_limit"] and g["uav"]["largest_ms"] > 190
    assert not g["wrist"]["over_limit"] and not g["rgb"]["over_limit"]
    r = _cli("info", p)
    assert r.returncode == 0 and "uav gap" in r.stderr and "pose_max_gap_ms" in r.stderr
