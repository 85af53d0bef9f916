"""outputs.mcap from a hand-built ReplayTrace: reads back with mcap and rosbags; deterministic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from dodgelab.export import outputs_mcap as om
from dodgelab.sim.trace import PerceptionRecord, PlanRecord, ReplayTrace
from dodgelab.types import (
    CameraModel,
    Keypoints2D,
    Person2D,
    ReleaseCandidate,
    RgbdFrame,
)

T0 = 1_700_000_000_123_456_789
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def make_trace(n_frames: int = 10, fps: float = 30.0, sim_hz: float = 500.0,
               cands_per_step: int = 3, seed: int = 0) -> ReplayTrace:
    """A plausible trial: a person, a throw, candidates after frame n/3, a plan per step after."""
    rng = np.random.default_rng(seed)
    dur = n_frames / fps
    sim_t = np.arange(0.0, dur, 1.0 / sim_hz)
    sim_p = np.stack([0.3 * sim_t, np.zeros_like(sim_t), 1.5 + 0.0 * sim_t], axis=1)
    rec_t = np.arange(0.0, dur, 1.0 / 120.0)
    rec_p = np.stack([np.zeros_like(rec_t), np.zeros_like(rec_t), 1.5 + 0.0 * rec_t], axis=1)
    pro_t = rec_t.copy()
    pro_p = np.stack([4.0 - 3.0 * pro_t, 0.1 * pro_t, 1.6 + 2.0 * pro_t - 4.905 * pro_t**2],
                     axis=1)
    dist = np.linalg.norm(pro_p - np.stack([0.3 * pro_t, 0 * pro_t, 1.5 + 0 * pro_t], 1), axis=1)
    perception, plans = [], []
    for i in range(n_frames):
        t = i / fps
        J = np.column_stack([4.2 + 0.01 * np.arange(17), rng.normal(0, 0.1, 17),
                             np.linspace(1.7, 0.1, 17)])
        valid = np.ones(17, bool)
        valid[3] = False
        uv = np.column_stack([300 + 3 * np.arange(17), 100 + 20 * np.arange(17)]).astype(float)
        score = np.full(17, 0.9)
        kp = Keypoints2D(stamp_ns=T0 + round(t * 1e9), persons=[Person2D(1, uv, score)])
        new = []
        if i >= n_frames // 3:
            for j in range(cands_per_step):
                new.append(ReleaseCandidate(
                    t_release_s=t - 0.05 * j, p0=np.array([4.0, 0.0, 1.6]),
                    v0=np.array([-3.0, 0.1 * j, 2.0]), survival_s=0.8, created_s=t,
                    person_id=1))
        perception.append(PerceptionRecord(
            t_s=t, t_visible_s=t + 0.02, keypoints=kp, joints=[(1, J, valid)],
            new_candidates=new, surviving=len(new) * 2,
            timings_ms={"pose": 5.0}))
        if new:
            st = t + 0.03 + np.linspace(0.0, 1.0, 50)
            pos = np.stack([0.3 * st, 0.5 * (st - t), 1.5 + 0 * st], axis=1)
            plans.append(PlanRecord(t_s=t + 0.02, t_active_s=t + 0.03, stamps_s=st,
                                    positions=pos, solve_ms=3.0 + i, evaluations=40,
                                    accepted=(i % 4 != 1)))
    events = {"first_keypoint": 0.0, "throw_detected": (n_frames // 3) / fps + 0.02,
              "risk_detected": (n_frames // 3) / fps + 0.02, "plan_start": None,
              "release": 0.3, "closest_approach": float(pro_t[np.argmin(dist)])}
    return ReplayTrace(
        trial="smoke_001", planner="uad", t0_ns=T0, sim_t=sim_t, sim_p=sim_p,
        sim_v=np.zeros_like(sim_p), recorded_t=rec_t, recorded_p=rec_p, projectile_t=pro_t,
        projectile_p=pro_p, distance_t=pro_t, distance=dist, perception=perception, plans=plans,
        events=events, ivory=(0.1, 0.05, 0.02), safety_radius_m=0.3, goal=np.array([0, 0, 1.5]),
        camera_K=K, camera_size=(640, 480))


def make_frames(n: int = 10, fps: float = 30.0, seed: int = 0) -> list[RgbdFrame]:
    """Synthetic 640x480 RGB-D frames with a moving blob and a camera pose."""
    rng = np.random.default_rng(seed)
    cam = CameraModel(640, 480, K)
    yy, xx = np.mgrid[0:480, 0:640]
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # optical -> Z up world
    T[:3, 3] = [-1.0, 0.0, 1.2]
    out = []
    for i in range(n):
        rgb = np.empty((480, 640, 3), np.uint8)
        rgb[..., 0] = (xx + 4 * i) % 256
        rgb[..., 1] = yy % 256
        rgb[..., 2] = 128
        blob = (xx - 200 - 5 * i) ** 2 + (yy - 240) ** 2 < 40**2
        rgb[blob] = 255
        depth = (4.0 + 0.001 * xx + rng.normal(0, 0.005, (480, 640))).astype(np.float32)
        depth[:20] = 0.0
        out.append(RgbdFrame(stamp_ns=T0 + round(i / fps * 1e9), rgb=rgb, depth_m=depth,
                             camera=cam, T_world_cam=T, index=i))
    return out


@pytest.fixture(scope="module")
def trace() -> ReplayTrace:
    return make_trace()


@pytest.fixture(scope="module")
def written(trace: ReplayTrace, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return om.write_outputs_mcap(trace, tmp_path_factory.mktemp("out") / "outputs.mcap")


def _read_mcap(path: Path) -> list[tuple[str, str, int, object]]:
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(ch.topic, sc.name, m.log_time, ros)
                for sc, ch, m, ros in r.iter_decoded_messages(log_time_order=False)]


def test_reads_back_with_mcap_topics_counts_values(trace: ReplayTrace, written: Path) -> None:
    msgs = _read_mcap(written)
    # file order is log-time order
    logs = [m[2] for m in msgs]
    assert logs == sorted(logs)
    by: dict[str, list] = {}
    for topic, schema, log, ros in msgs:
        by.setdefault(topic, []).append((schema, log, ros))
    with_cands = [p for p in trace.perception if p.new_candidates]
    accepted = [p for p in trace.plans if p.accepted]
    assert 0 < len(accepted) < len(trace.plans)
    assert len(by[om.T_JOINTS]) == len(trace.perception)
    assert len(by[om.T_CANDIDATES]) == len(with_cands)
    assert len(by[om.T_ENVELOPES]) == len(with_cands)
    assert len(by[om.T_PLAN]) == len(accepted)
    assert len(by[om.T_DISTANCE]) == len(trace.distance)
    assert len(by[om.T_EVENTS]) == sum(v is not None for v in trace.events.values())
    n_pose = len(by[om.T_UAV_POSE])
    rate = (n_pose - 1) / (trace.sim_t[-1] - trace.sim_t[0])
    assert rate <= 200.0 + 1e-6 and n_pose >= len(trace.sim_t) // 3
    assert {s for s, _, _ in by[om.T_ENVELOPES]} == {"visualization_msgs/msg/MarkerArray"}
    assert by[om.T_CANDIDATES][0][0] == "dodgelab_msgs/msg/Candidates"

    # values
    assert np.allclose([r.data for _, _, r in by[om.T_DISTANCE]], trace.distance)
    assert [lt for _, lt, _ in by[om.T_DISTANCE]] == [
        T0 + round(t * 1e9) for t in trace.distance_t]
    for (_, lt, path), plan in zip(by[om.T_PLAN], accepted, strict=True):
        assert lt == T0 + round(plan.t_active_s * 1e9)
        pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                        for p in path.poses])
        assert np.array_equal(pts, plan.positions)
        st = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in path.poses]
        assert st == [T0 + round(s * 1e9) for s in plan.stamps_s]
    _, lt, c0 = by[om.T_CANDIDATES][0]
    rec0 = with_cands[0]
    assert lt == T0 + round(rec0.t_visible_s * 1e9)
    assert c0.header.stamp.sec * 10**9 + c0.header.stamp.nanosec == T0 + round(rec0.t_s * 1e9)
    assert (c0.alpha, c0.beta, c0.gamma) == trace.ivory
    assert len(c0.candidates) == len(rec0.new_candidates)
    cand = rec0.new_candidates[1]
    m = c0.candidates[1]
    assert (m.v0.x, m.v0.y, m.v0.z) == tuple(cand.v0)
    assert m.survival_s == cand.survival_s
    assert m.t_release.sec * 10**9 + m.t_release.nanosec == T0 + round(cand.t_release_s * 1e9)
    j = by[om.T_JOINTS][0][2]
    J, valid = trace.perception[0].joints[0][1:]
    assert [v for v in j.persons[0].valid] == list(valid)
    assert np.allclose([[p.x, p.y, p.z] for p in j.persons[0].joints], J)
    names = [e.name for _, _, e in by[om.T_EVENTS]]
    assert "plan_start" not in names and set(names) == {
        k for k, v in trace.events.items() if v is not None}


def test_envelope_markers_match_ivory(trace: ReplayTrace, written: Path) -> None:
    msgs = [m for m in _read_mcap(written) if m[0] == om.T_ENVELOPES]
    _, _, lt, arr = msgs[0]
    rec0 = next(p for p in trace.perception if p.new_candidates)
    lines = [m for m in arr.markers if m.ns == "trajectory"]
    spheres = [m for m in arr.markers if m.ns.startswith("envelope/")]
    assert len(lines) == len(rec0.new_candidates)
    assert all(m.type == 4 for m in lines) and all(m.type == 2 for m in spheres)
    c = rec0.new_candidates[0]
    env0 = [m for m in spheres if m.ns == f"envelope/{lines[0].id}"]
    assert len(env0) == int(np.ceil(c.survival_s / om.SPHERE_STEP_S)) + 1
    # sphere j sits on the ballistic path at θ_j with diameter 2 (R(θ_j) + R_s)
    a, b, g = trace.ivory
    for mk in (env0[0], env0[3], env0[-1]):
        th = min(mk.id * om.SPHERE_STEP_S, c.survival_s)
        p = np.asarray(c.p0) + np.asarray(c.v0) * th - [0, 0, 0.5 * 9.81 * th * th]
        pos = mk.pose.position
        assert np.allclose([pos.x, pos.y, pos.z], p)
        assert mk.scale.x == pytest.approx(2 * (a * th * th + b * th + g + trace.safety_radius_m))
    # lifetime ends at expiry t_release + T_s (seen from the log time)
    life = lines[0].lifetime.sec + lines[0].lifetime.nanosec * 1e-9
    assert life == pytest.approx(c.t_release_s + c.survival_s - rec0.t_visible_s, abs=1e-9)
    first = lines[0].points[0]
    assert (first.x, first.y, first.z) == tuple(c.p0)


def test_reads_back_with_rosbags(trace: ReplayTrace, written: Path) -> None:
    from rosbags.highlevel import AnyReader

    from dodgelab.log.typestore import base_typestore

    with AnyReader([written], default_typestore=base_typestore()) as r:
        topics = {c.topic: c.msgtype for c in r.connections}
        assert topics == dict(om.TOPICS)
        counts: dict[str, int] = {}
        dist = []
        for conn, _t, raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == om.T_DISTANCE:
                dist.append(r.deserialize(raw, conn.msgtype).data)
            if conn.topic == om.T_ENVELOPES and counts[conn.topic] == 1:
                arr = r.deserialize(raw, conn.msgtype)
                assert arr.markers and arr.markers[0].ns == "trajectory"
    assert np.allclose(dist, trace.distance)
    assert counts[om.T_PLAN] == sum(p.accepted for p in trace.plans)


def test_byte_identical_and_atomic(trace: ReplayTrace, written: Path, tmp_path: Path) -> None:
    again = om.write_outputs_mcap(make_trace(), tmp_path / "again.mcap")
    assert again.read_bytes() == written.read_bytes()
    assert not list(tmp_path.glob("*.part"))
    # a different trace gives different bytes (the test can fail)
    other = make_trace(seed=1)
    assert om.write_outputs_mcap(other, tmp_path / "o.mcap").read_bytes() != written.read_bytes()


def test_empty_trace_writes_valid_file(tmp_path: Path) -> None:
    e = np.zeros(0)
    tr = ReplayTrace(trial="t", planner="hover", t0_ns=T0, sim_t=e, sim_p=np.zeros((0, 3)),
                     sim_v=np.zeros((0, 3)), recorded_t=e, recorded_p=np.zeros((0, 3)),
                     projectile_t=e, projectile_p=np.zeros((0, 3)), distance_t=e, distance=e)
    p = om.write_outputs_mcap(tr, tmp_path / "e.mcap")
    assert _read_mcap(p) == []
    with open(p, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and {c.topic for c in s.channels.values()} == set(dict(om.TOPICS))


def test_pose_decimation() -> None:
    t = np.arange(0, 1, 1 / 1000)
    idx = om.pose_indices(t)
    assert idx[0] == 0 and idx[-1] == len(t) - 1
    assert np.all(np.diff(t[idx[:-1]]) >= 1 / 200 - 1e-9)
    assert np.array_equal(om.pose_indices(np.arange(0, 1, 1 / 100)), np.arange(100))


def test_non_finite_candidates_are_left_out(tmp_path: Path) -> None:
    tr = make_trace()
    rec = next(p for p in tr.perception if p.new_candidates)
    good = len(rec.new_candidates)
    rec.new_candidates.append(ReleaseCandidate(
        t_release_s=float("nan"), p0=np.zeros(3), v0=np.ones(3), survival_s=0.5,
        created_s=rec.t_s))
    tr.events["closest_approach"] = float("nan")
    msgs = _read_mcap(om.write_outputs_mcap(tr, tmp_path / "n.mcap"))
    first = next(m for m in msgs if m[0] == om.T_CANDIDATES)[3]
    assert len(first.candidates) == good
    assert "closest_approach" not in [m[3].name for m in msgs if m[0] == om.T_EVENTS]


def test_stamps_in_bulk_equal_one_by_one() -> None:
    from dodgelab.export.outputs_mcap import _ns, ns_many

    rng = np.random.default_rng(2)
    t = np.concatenate([rng.uniform(-3, 40, 500), np.arange(-8, 9) * 0.5e-9,  # ties
                        [0.0, 1.5e-9, 2.5e-9, -1.0]])
    for t0 in (0, 5, 1_700_000_000_123_456_789):
        assert ns_many(t0, t) == [_ns(t0, x) for x in t.tolist()]
    assert ns_many(7, np.zeros(0)) == []
