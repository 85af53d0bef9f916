"""Real rigs: a mount without /tf_static, compressedDepth as the transport writes it,
rosbag2 folders, folders of logs, and the mocap drivers' topic names."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bagfactory as bf
import cv2
import numpy as np
import pytest

from dodgelab.config import ConfigError, load_config
from dodgelab.errors import MissingRoleError, NotARecordingError
from dodgelab.log import decode, open_recording
from dodgelab.log.inspect import info
from dodgelab.log.msgs import MsgFactory
from dodgelab.log.topics import detect_roles

F = MsgFactory()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dodgelab.cli", *map(str, args)],
                          capture_output=True, text=True, check=False)


# -- compressedDepth, encoded here as compressed_depth_image_transport does -------------

def _transport_encode(depth: np.ndarray, encoding: str, depth_max: float = 10.0,
                      depth_quantization: float = 100.0, fmt_suffix: str = " png"):
    """An independent re-statement of the transport's publisher: a 12-byte ConfigHeader
    (int32 format = INV_DEPTH (0), float32 depthParam[2]) then a PNG. 16UC1: depths above
    depth_max (in mm) become 0, the PNG holds millimetres. 32FC1: q = A / z + B in
    float32, stored as uint16 by C++ truncation, with A = z0 (z0 + 1), B = 1 - A / max;
    z >= max and NaN give 0."""
    header = np.zeros(3, "<i4").view(np.uint8)
    if encoding == "32FC1":
        z = depth.astype(np.float32)
        qa = np.float32(depth_quantization) * np.float32(depth_quantization + 1.0)
        qb = np.float32(1.0) - qa / np.float32(depth_max)
        inv = np.zeros(z.shape, np.uint16)
        ok = z < np.float32(depth_max)  # NaN compares false
        with np.errstate(divide="ignore"):
            val = qa / z[ok] + qb
        inv[ok] = np.where(np.isfinite(val) & (val < 65536), np.trunc(val), 0).astype(np.uint16)
        header = np.concatenate([np.zeros(1, "<i4").view(np.uint8),
                                 np.array([qa, qb], "<f4").view(np.uint8)])
        img = inv
    else:
        img = depth.astype(np.uint16).copy()
        img[img > np.uint16(depth_max * 1000.0)] = 0
    ok, png = cv2.imencode(".png", img)
    assert ok
    data = np.concatenate([header, np.frombuffer(png.tobytes(), np.uint8)])
    return F.T["sensor_msgs/msg/CompressedImage"](
        header=F.header(1, "cam"), format=f"{encoding}; compressedDepth{fmt_suffix}", data=data)


@pytest.mark.parametrize("depth_max,z0", [(10.0, 100.0), (6.0, 50.0)])
def test_compressed_depth_32fc1_decodes_to_true_depth_within_quantisation(depth_max, z0):
    rng = np.random.default_rng(3)
    z = rng.uniform(0.3, depth_max - 0.01, (48, 64)).astype(np.float32)
    z[0, :5] = np.nan
    z[1, :5] = depth_max + 1.0  # beyond range: invalid
    z[2, 0] = 4.0
    msg = _transport_encode(z, "32FC1", depth_max, z0)
    out = decode.depth_image(msg, "/d")
    assert out.dtype == np.float32 and out.shape == z.shape
    valid = np.isfinite(z) & (z < depth_max)
    assert np.all(out[~valid] == 0.0)
    a = z0 * (z0 + 1)
    # truncation: q in (A/z + B - 1, A/z + B], so z <= decoded < z + z^2 / (A - z)
    err = out[valid] - z[valid]
    bound = z[valid] ** 2 / (a - z[valid]) + 1e-4
    assert np.all(err >= -1e-4) and np.all(err <= bound)
    assert abs(out[2, 0] - 4.0) < 4.0 ** 2 / a  # 4.0 m, which reading the PNG as mm gave as 1.516


def test_compressed_depth_16uc1_both_format_strings():
    mm = np.full((48, 64), 2345, np.uint16)
    mm[:, :3] = 0
    mm[5, 5] = 12000  # beyond 10 m: the transport zeroes it
    for suffix in (" png", ""):  # ROS 2 "16UC1; compressedDepth png", ROS 1 without
        out = decode.depth_image(_transport_encode(mm, "16UC1", fmt_suffix=suffix), "/d")
        assert np.allclose(out[10, 10], 2.345) and out[0, 0] == 0 and out[5, 5] == 0


def test_compressed_depth_unknown_variants_are_encoding_errors():
    from dodgelab.errors import EncodingError

    mm = np.full((8, 8), 1000, np.uint16)
    msg = _transport_encode(mm, "16UC1", fmt_suffix=" rvl")
    with pytest.raises(EncodingError, match="rvl"):
        decode.depth_image(msg, "/d")
    bad = _transport_encode(mm.astype(np.float32), "32FC1")
    bad.data[4:12] = 0  # no quantisation parameters
    with pytest.raises(EncodingError, match="quantisation"):
        decode.depth_image(bad, "/d")


# -- the camera mount without /tf_static ---------------------------------------------------

MOUNT = f"{bf.P_UAV_CAM[0]},{bf.P_UAV_CAM[1]},{bf.P_UAV_CAM[2]}," + ",".join(
    str(v) for v in bf.q_uav_cam())


def test_ros1_bag_without_tf_static_reads_with_a_configured_mount(tmp_path):
    p = bf.write_ros1(tmp_path / "notf.bag", tf_static=False)
    rec = open_recording(p)
    assert "tf_static" not in rec.roles
    with pytest.raises(MissingRoleError, match="--mount"):
        rec.require(["uav", "tf_static"])
    cfg = load_config(mount=MOUNT)
    rec = open_recording(p, config=cfg.log)
    rec.require(["uav", "tf_static"])  # the configured mount stands in
    data = rec.read()
    expect = np.eye(4)
    expect[:3, :3] = bf.R_UAV_CAM
    expect[:3, 3] = bf.P_UAV_CAM
    assert np.allclose(data.T_uav_cam, expect, atol=1e-9)
    f = data.frames[3]
    assert np.allclose(f.T_world_cam[:3, 3], bf.uav_pos(f.stamp_ns) + bf.P_UAV_CAM, atol=1e-6)
    res = info(rec, check=True)
    assert res["mount"]["from_config"] and res["mount"]["translation_m"] == pytest.approx(
        list(bf.P_UAV_CAM))


def test_mount_in_the_config_file_and_its_default_rotation(tmp_path):
    toml = tmp_path / "rig.toml"
    toml.write_text('[log.camera_mount]\nparent = "uav"\nchild = "camera_color_optical_frame"'
                    '\ntranslation = [0.1, 0.0, 0.05]\n')
    cfg = load_config(toml)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(cfg.log.camera_mount["quaternion"]).as_matrix()
    assert np.allclose(R, bf.R_UAV_CAM)  # forward-looking optical frame by default
    p = bf.write_mcap(tmp_path / "a.mcap", tf_static=False)
    data = open_recording(p, config=cfg.log).read()
    assert np.allclose(data.T_uav_cam[:3, :3], bf.R_UAV_CAM)


@pytest.mark.parametrize("table,match", [
    ('translation = [0.1, 0.0]', "3 finite numbers"),
    ('translation = [0.1, 0.0, "x"]', "3 finite numbers"),
    ('translation = [0.1, 0.0, nan]', "3 finite numbers"),
    ('translation = [100.0, 0.0, 50.0]', "metres"),
    ('translation = [0.1, 0, 0]\nquaternion = [0, 0, 0, 0]', "unit quaternion"),
    ('translation = [0.1, 0, 0]\nframe = "x"', "unknown key"),
    ('parent = ""\ntranslation = [0.1, 0, 0]', "empty"),
    ('quaternion = [0, 0, 0, 1]', "required"),
])
def test_bad_mount_tables_are_config_errors(tmp_path, table, match):
    toml = tmp_path / "rig.toml"
    toml.write_text("[log.camera_mount]\n" + table + "\n")
    with pytest.raises(ConfigError, match=match):
        load_config(toml)


def test_cli_replay_of_a_ros1_bag_without_tf_static(tmp_path):
    p = bf.write_ros1(tmp_path / "notf.bag", tf_static=False, n_frames=20)
    r = _cli("replay", p, "--out", tmp_path / "no", "--no-rerun")
    assert r.returncode == 6 and "--mount" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "no").exists()
    r = _cli("replay", p, "--out", tmp_path / "out", "--no-rerun", "--mount", MOUNT)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "result.json").is_file()
    r = _cli("info", p, "--mount", "1,2")
    assert r.returncode == 8 and "--mount" in r.stderr


# -- rosbag2 folders and folders of logs ------------------------------------------------

@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_folder_replays_as_one_log(tmp_path, storage):
    bag = bf.write_rosbag2(tmp_path / "trial_a", storage=storage, n_frames=20)
    out = tmp_path / "out"
    r = _cli("replay", bag, "--out", out, "--no-rerun")
    assert r.returncode == 0, r.stderr
    assert (out / "result.json").is_file() and not (out / "results.jsonl").exists()
    assert json.loads((out / "result.json").read_text())["trial"] == "trial_a"


def test_info_of_a_folder_of_logs_prints_one_summary_each(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    bf.write_mcap(d / "a.mcap")
    bf.write_mcap(d / "b.mcap", n_frames=5)
    bf.write_rosbag2(d / "c", storage="mcap")
    r = _cli("info", d, "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert [Path(x["path"]).name for x in res] == ["a.mcap", "b.mcap", "c"]
    assert res[1]["messages"] < res[0]["messages"]
    with pytest.raises(NotARecordingError, match="folder of 3 logs"):
        open_recording(d)
    r = _cli("info", d)
    assert r.returncode == 0 and r.stdout.count("duration") == 3


# -- drivers' topic names ----------------------------------------------------------------

PS, TS = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped"
IMG, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"


def test_vicon_bridge_natnet_and_ros1_realsense_names_are_detected():
    roles = detect_roles({
        "/camera/color/image_raw": IMG, "/camera/aligned_depth_to_color/image_raw": IMG,
        "/camera/depth/image_rect_raw": IMG, "/camera/color/camera_info": INFO,
        "/vicon/drone1/drone1": TS, "/vicon/throwing_hand/hand": TS,
        "/tennis_ball/pose_stamped": PS})
    assert roles["rgb"] == "/camera/color/image_raw"
    assert roles["depth"] == "/camera/aligned_depth_to_color/image_raw"
    assert roles["camera_info"] == "/camera/color/camera_info"
    assert roles["uav"] == "/vicon/drone1/drone1"
    assert roles["wrist"] == "/vicon/throwing_hand/hand"
    assert roles["projectile"] == "/tennis_ball/pose_stamped"
    roles = detect_roles({"/natnet_ros/uav/pose": PS, "/natnet_ros2/wrist/pose_stamped": PS})
    assert roles["uav"] == "/natnet_ros/uav/pose"
    assert roles["wrist"] == "/natnet_ros2/wrist/pose_stamped"


def test_vicon_bag_reads_its_bodies(tmp_path):
    p = bf.write_mcap(tmp_path / "v.mcap", mocap_topic="/vicon/{}/{}")
    rec = open_recording(p)
    assert rec.roles["uav"] == "/vicon/uav/uav" and rec.roles["projectile"] == "/vicon/ball/ball"
    d = rec.read()
    assert len(d.tracks["uav"]) > 10


# -- a Y-up mocap world (OptiTrack Motive's default) ---------------------------------------

def test_y_up_mocap_reads_as_its_z_up_twin(tmp_path):
    """The same motion recorded in a Y-up world (written there by scipy) reads, with
    log.mocap_up_axis = "y", as the Z-up recording: every track and every frame's camera
    pose agree; read as Z up it does not (the option is what turns it)."""
    z = open_recording(bf.write_mcap(tmp_path / "z.mcap")).read()
    yp = bf.write_mcap(tmp_path / "y.mcap", y_up=True)
    y = open_recording(yp, config=load_config(sets=["log.mocap_up_axis=y"]).log).read()
    for role in ("uav", "wrist", "projectile"):
        a, b = z.tracks[role], y.tracks[role]
        assert np.array_equal(a.t_ns, b.t_ns)
        assert np.allclose(a.p, b.p, atol=1e-12)
        assert np.allclose(np.abs(np.sum(a.q * b.q, axis=1)), 1.0, atol=1e-12)  # q ~ -q
    assert len(z.frames) == len(y.frames) > 0
    for fz, fy in zip(z.frames, y.frames, strict=True):
        assert np.allclose(fz.T_world_cam, fy.T_world_cam, atol=1e-9)
    unturned = open_recording(yp).read()
    assert not np.allclose(unturned.tracks["uav"].p, z.tracks["uav"].p, atol=1e-3)


def test_mocap_up_axis_is_checked():
    with pytest.raises(ConfigError, match="mocap_up_axis"):
        load_config(sets=["log.mocap_up_axis=x"])
