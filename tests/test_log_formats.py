"""Every container and encoding reads back to the same frames, poses and keypoints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bagfactory as bf
import numpy as np
import pytest
from cliout import message_lines
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dodgelab.config import Config, LogConfig
from dodgelab.errors import MissingRoleError
from dodgelab.log import ROLES, open_recording
from dodgelab.log.inspect import info
from dodgelab.log.writer import McapBagWriter
from dodgelab.metrics.result import build_result
from dodgelab.sim.replay import run_replay


def _check_frames(data, n=10, depth_exact=True):
    assert len(data.frames) == n
    for i, f in enumerate(data.frames):
        assert f.rgb is not None and f.rgb.shape == (bf.H, bf.W, 3)
        assert f.depth_m is not None and f.depth_m.shape == (bf.H, bf.W)
        if depth_exact:
            assert abs(float(f.depth_m[10, 10]) - (2.0 + 0.01 * i)) < 1.5e-6
        assert f.depth_m[10, 0] == 0.0  # invalid band
        # T_world_cam = T_world_uav(t) . T_uav_cam, UAV at (t, 0, 1.5) with identity attitude
        expected_t = bf.uav_pos(f.stamp_ns) + bf.P_UAV_CAM
        np.testing.assert_allclose(f.T_world_cam[:3, 3], expected_t, atol=1e-9)
        np.testing.assert_allclose(f.T_world_cam[:3, :3], bf.R_UAV_CAM, atol=1e-12)
        if f.keypoints is not None:
            assert f.keypoints.stamp_ns == f.stamp_ns
            assert f.keypoints.persons[0].uv[3, 0] == 33.0
    assert set(data.tracks) == {"uav", "wrist", "projectile"}
    assert data.camera is not None and data.camera.fx == 50.0


def test_camera_mount_waits_for_the_whole_static_tree(tmp_path):
    """The UAV's mount arrives 0.2 s after the driver's optical frame (and after the
    first images): every frame still gets the composed mount, none the partial one."""
    p = bf.write_mcap(tmp_path / "split.mcap", tf_split_ns=200_000_000)
    data = open_recording(p).read()
    _check_frames(data)
    assert "tf_mount_changes" not in data.stats
    np.testing.assert_allclose(data.T_uav_cam[:3, 3], bf.P_UAV_CAM, atol=1e-12)


def test_a_mount_later_than_the_wait_is_reported(tmp_path):
    p = bf.write_mcap(tmp_path / "late.mcap", n_frames=30, tf_split_ns=600_000_000)
    data = open_recording(p, config=LogConfig(tf_static_wait_ms=200.0)).read()
    ch = data.stats["tf_mount_changes"]
    assert len(ch) == 1 and abs(ch[0]["shift_m"] - np.linalg.norm(bf.P_UAV_CAM)) < 1e-6
    n = ch[0]["after_frames"]
    # the frames whose 0.2 s wait ended before the UAV's mount arrived (0.6 s) went out
    # with the driver's optical frame alone
    stamps = np.array([f.stamp_ns for f in data.frames])
    assert n == int(np.sum(stamps + 200_000_000 < bf.T0 + 600_000_000)) == 12
    for f in data.frames[:n]:
        np.testing.assert_allclose(f.T_world_cam[:3, 3], bf.uav_pos(f.stamp_ns), atol=1e-9)
    for f in data.frames[n:]:
        np.testing.assert_allclose(f.T_world_cam[:3, 3], bf.uav_pos(f.stamp_ns)
                                   + bf.P_UAV_CAM, atol=1e-9)
    cfg = Config()
    cfg.log.tf_static_wait_ms = 200.0
    rec = build_result(run_replay(p, planner="hover", config=cfg), cfg)["recording"]
    assert rec["frames_before_final_mount"] == n  # the replay result says so too


def test_info_check_reports_the_mount_and_a_late_tf_static(tmp_path):
    p = bf.write_mcap(tmp_path / "late.mcap", n_frames=30, tf_split_ns=600_000_000)
    mt = info(open_recording(p), check=True)["mount"]
    assert mt["root_frame"] == "uav" and mt["camera_frame"] == "camera_color_optical_frame"
    np.testing.assert_allclose(mt["translation_m"], bf.P_UAV_CAM, atol=1e-6)
    assert mt["tf_static_messages"] == 2 and not mt["late"]
    assert abs(mt["last_tf_static_after_first_image_s"] - 0.59) < 1e-6  # images from 10 ms
    late = info(open_recording(p, config=LogConfig(tf_static_wait_ms=200.0)), check=True)
    assert late["mount"]["late"] is True


def test_info_check_fails_when_messages_do_not_decode(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    dl = [sys.executable, "-m", "dodgelab.cli", "info", str(p), "--check"]
    assert subprocess.run(dl, capture_output=True, check=False).returncode == 0
    r = subprocess.run(dl + ["--topic", "wrist=/camera/camera/color/camera_info"],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 7 and "wrist 10/10" in r.stderr and "Traceback" not in r.stderr


def test_bare_mcap_all_roles(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    rec = open_recording(p)
    assert set(ROLES) <= set(rec.roles)
    data = rec.read()
    _check_frames(data)
    assert data.frames[3].rgb[0, 0, 0] == 3
    assert all(f.keypoints is not None for f in data.frames)


def test_rosbag2_sqlite3_bgr8_32fc1(tmp_path):
    p = bf.write_rosbag2(tmp_path / "bag", rgb_encoding="bgr8", depth_encoding="32FC1")
    rec = open_recording(p)
    assert rec.kind == "rosbag2-sqlite3"
    data = rec.read()
    _check_frames(data)
    assert data.frames[5].rgb[0, 0].tolist() == [5, 0, 0]  # bgr8 came back as RGB
    res = info(rec, check=True)
    assert all(c["failed"] == 0 and c["decoded"] > 0 for c in res["check"].values())
    assert res["images"]["depth"]["encodings"] == ["32FC1"]
    assert res["images"]["rgb"]["encodings"] == ["bgr8"]


def test_rosbag2_mcap_folder(tmp_path):
    p = bf.write_rosbag2(tmp_path / "bag", storage="mcap")
    rec = open_recording(p)
    assert rec.kind == "rosbag2-mcap"
    _check_frames(rec.read())


def test_ros1_bag_jpeg_and_compressed_depth(tmp_path):
    p = bf.write_ros1(tmp_path / "a.bag", compressed="jpeg")
    rec = open_recording(p)
    assert rec.kind == "ros1"
    assert rec.roles["rgb"] == "/camera/color/image_raw/compressed"
    assert rec.roles["depth"] == "/camera/aligned_depth_to_color/image_raw/compressedDepth"
    data = rec.read()
    _check_frames(data, depth_exact=True)
    res = info(rec, check=True)
    assert set(res["check"]) >= set(ROLES)
    assert all(c["failed"] == 0 and c["decoded"] > 0 for c in res["check"].values())
    assert res["check"]["rgb"]["decoded"] == 10


def test_info_json_fields(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    res = info(open_recording(p))
    assert abs(res["duration_s"] - 0.391667) < 1e-3
    t = {x["name"]: x for x in res["topics"]}
    assert t["/vrpn_mocap/uav/pose"]["count"] == 48
    assert abs(t["/vrpn_mocap/uav/pose"]["rate_hz"] - 120.0) < 0.01
    assert abs(t["/camera/camera/color/image_raw"]["rate_hz"] - 30.0) < 0.01
    # keypoints are logged 15 ms after the image stamp (inference latency)
    assert abs(res["clock"]["log_minus_stamp_ms"]["keypoints"] - 15.0) < 1e-3


def test_topic_override_and_missing_role(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    rec = open_recording(p, topics={"projectile": "/vrpn_mocap/wrist/pose"})
    assert rec.roles["projectile"] == "/vrpn_mocap/wrist/pose"
    with pytest.raises(MissingRoleError, match="/vrpn_mocap/uav/pose"):
        open_recording(p, topics={"uav": "/nope"})
    rec = open_recording(bf.write_mcap(tmp_path / "b.mcap"))
    rec.roles.pop("uav")
    with pytest.raises(MissingRoleError, match=r"--topic uav=TOPIC"):
        rec.require(["rgb", "uav"])


def _rigid_bodies_store(body_def: str):
    """A Humble store with mocap4r2 RigidBody defined as ``body_def``, its message
    factory, and the RigidBody / RigidBodies classes."""
    from dodgelab.log.msgs import MsgFactory

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(body_def, "mocap4r2_msgs/msg/RigidBody"))
    types.update(get_types_from_msg(
        "std_msgs/Header header\nuint32 frame_number\nmocap4r2_msgs/RigidBody[] rigidbodies",
        "mocap4r2_msgs/msg/RigidBodies"))
    ts.register(types)
    return (ts, MsgFactory(ts), ts.types["mocap4r2_msgs/msg/RigidBody"],
            ts.types["mocap4r2_msgs/msg/RigidBodies"])


def test_embedded_definitions_win_mocap4r2_rigid_bodies(tmp_path):
    """A type unknown to the stock store decodes through the definition in the bag."""
    ts, f, RB, RBS = _rigid_bodies_store("string rigid_body_name\ngeometry_msgs/Pose pose")
    path = tmp_path / "rb.mcap"
    with McapBagWriter(path, ts=ts) as w:
        for k in range(20):
            t = bf.T0 + k * 10_000_000
            bodies = [RB(rigid_body_name="drone1", pose=f.pose(np.array([k, 0, 1.0]),
                                                               np.array([0, 0, 0, 1.0]))),
                      RB(rigid_body_name="ball", pose=f.pose(np.array([0, k, 2.0]),
                                                             np.array([0, 0, 0, 1.0])))]
            w.write("/rigid_bodies", "mocap4r2_msgs/msg/RigidBodies",
                    RBS(header=f.header(t, "world"), frame_number=k, rigidbodies=bodies), t)
    rec = open_recording(path)
    assert rec.roles["uav"] == "/rigid_bodies#drone1"
    assert rec.roles["projectile"] == "/rigid_bodies#ball"
    data = rec.read()
    np.testing.assert_allclose(data.tracks["uav"].p[:, 0], np.arange(20))
    np.testing.assert_allclose(data.tracks["projectile"].p[:, 1], np.arange(20))
    res = info(rec, check=True)
    assert res["check"]["uav"] == {"decoded": 20, "failed": 0}


def test_cli_info_json_and_exit_codes(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    cmd = [sys.executable, "-m", "dodgelab.cli", "info", str(p), "--json", "--check"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(ROLES) <= set(d["roles"]) and d["check"]["rgb"]["decoded"] == 10
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "info", str(tmp_path / "no")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 3 and "no such file" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "x.txt").write_text("hello")
    r = subprocess.run([sys.executable, "-m", "dodgelab.cli", "info", str(tmp_path / "x.txt")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 4 and "not a recording" in r.stderr
    assert len(message_lines(r.stderr)) == 1


def test_color_depth_size_mismatch_is_clear(tmp_path, monkeypatch):
    p = bf.write_mcap(tmp_path / "a.mcap")
    rec = open_recording(p)
    orig = bf.depth_m
    assert orig is not None
    from dodgelab.errors import EncodingError
    from dodgelab.log import decode as dec

    monkeypatch.setattr(dec, "depth_image", lambda m, t="": np.zeros((10, 10), np.float32))
    with pytest.raises(EncodingError, match="aligned"):
        rec.read()


def test_frames_stream_equals_read(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    a = [f.stamp_ns for f in open_recording(p).iter_frames()]
    b = [f.stamp_ns for f in open_recording(p).read().frames]
    assert a == b and len(a) == 10 and a == sorted(a)


def test_images_false_skips_image_topics(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    data = open_recording(p).read(images=False)
    assert data.frames == [] and len(data.tracks["uav"]) == 48


def test_path_is_never_modified(tmp_path):
    p = bf.write_mcap(tmp_path / "a.mcap")
    before = Path(p).read_bytes()
    info(open_recording(p), check=True)
    open_recording(p).read()
    assert Path(p).read_bytes() == before


@pytest.mark.parametrize("lag_ms", [-20.0, 5.0, 50.0])
def test_mocap_clock_offset_is_corrected_once(tmp_path, lag_ms):
    """Mocap stamped ``lag`` behind the camera; ``log.mocap_offset_ms = lag`` undoes it."""
    from dodgelab.config import LogConfig

    p = bf.write_mcap(tmp_path / "a.mcap", mocap_lag_ns=int(lag_ms * 1e6))
    data = open_recording(p, config=LogConfig(mocap_offset_ms=lag_ms)).read()
    posed = [f for f in data.frames if f.T_world_cam is not None]
    assert len(posed) >= 8
    for f in posed:
        np.testing.assert_allclose(f.T_world_cam[:3, 3], bf.uav_pos(f.stamp_ns) + bf.P_UAV_CAM,
                                   atol=1e-9)
    # the saved track is on the camera clock too: it equals the truth at its stamps
    tr = data.tracks["uav"]
    np.testing.assert_allclose(tr.p[:, 0], (tr.t_ns - bf.T0) * 1e-9, atol=1e-9)
    # without the correction the camera pose is off by the lag times the UAV speed (1 m/s)
    raw = open_recording(p).read()
    f = next(f for f in raw.frames if f.T_world_cam is not None)
    err = f.T_world_cam[0, 3] - (bf.uav_pos(f.stamp_ns)[0] + bf.P_UAV_CAM[0])
    assert abs(err - lag_ms * 1e-3) < 1e-6


def _rigid_bodies_bag(path, body_def: str, name_field: str, offset: float, **extra):
    """mocap4r2 RigidBodies with RigidBody defined as ``body_def`` (``extra``: other fields)."""
    ts, f, RB, RBS = _rigid_bodies_store(body_def)
    with McapBagWriter(path, ts=ts) as w:
        for k in range(10):
            t = bf.T0 + k * 10_000_000
            pose = f.pose(np.array([k + offset, 0, 1.0]), np.array([0, 0, 0, 1.0]))
            w.write("/rigid_bodies", "mocap4r2_msgs/msg/RigidBodies",
                    RBS(header=f.header(t, "world"), frame_number=k,
                        rigidbodies=[RB(**{name_field: "drone1", "pose": pose, **extra})]), t)
    return path


def test_bags_with_different_definitions_of_one_type_each_decode_their_own(tmp_path):
    """The per-process store of embedded definitions is keyed on their text, not the names."""
    a = _rigid_bodies_bag(tmp_path / "a.mcap", "string rigid_body_name\ngeometry_msgs/Pose pose",
                          "rigid_body_name", 0.0)
    # another layout of the same type: the pose first, then an id, then the name
    b = _rigid_bodies_bag(tmp_path / "b.mcap", "geometry_msgs/Pose pose\nint32 id\nstring name",
                          "name", 100.0, id=7)
    for path, offset in [(a, 0.0), (b, 100.0), (a, 0.0)]:
        rec = open_recording(path)
        assert rec.roles["uav"] == "/rigid_bodies#drone1"
        np.testing.assert_allclose(rec.read().tracks["uav"].p[:, 0], np.arange(10) + offset)
