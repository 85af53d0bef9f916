"""The array CDR encoders against rosbags' serializer of the same MsgFactory message."""

from __future__ import annotations

import numpy as np
import pytest

from dodgelab.log import cdr
from dodgelab.log import msgs as M  # noqa: N812
from dodgelab.types import ReleaseCandidate

F = M.MsgFactory()


def _ser(msg: object, msgtype: str) -> bytes:
    return bytes(F.ts.serialize_cdr(msg, msgtype))


@pytest.mark.parametrize("frame", ["world", "", "a_longer_frame_name/x"])
def test_pose_stamped_and_float64(frame: str) -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        p, q = rng.normal(size=3), rng.normal(size=4)
        t = int(rng.integers(0, 2 * 10**18))
        assert cdr.encode_pose_stamped(t, frame, p, q) == _ser(
            F.pose_stamped(t, frame, p, q), M.POSE_STAMPED)
        v = float(rng.normal())
        assert cdr.encode_float64(v) == _ser(F.float64(v), M.FLOAT64)


@pytest.mark.parametrize("n", [0, 1, 7])
def test_path(n: int) -> None:
    rng = np.random.default_rng(n)
    P = rng.normal(size=(n, 3))
    S = np.sort(rng.integers(0, 10**12, n))
    assert cdr.encode_path(123_456_789_012, P, S, "wor") == _ser(
        F.path(123_456_789_012, P, S, "wor"), M.PATH)


def test_event_joints_candidates() -> None:
    rng = np.random.default_rng(3)
    assert cdr.encode_event(5, "switch", "t=1.0s") == _ser(F.event(5, "switch", "t=1.0s"),
                                                            M.EVENT)
    persons = [(3, rng.normal(size=(17, 3)), rng.random(17) > 0.5),
               (-1, rng.normal(size=(2, 3)), np.array([True, False]))]
    for ps in (persons, [], persons[1:]):
        assert cdr.encode_joints3d(77, ps, "world") == _ser(F.joints3d(77, ps, "world"),
                                                             M.JOINTS_3D)
    cands = [ReleaseCandidate(t_release_s=float(rng.random()), person_id=int(i), joint=9 + i,
                              p0=rng.normal(size=3), v0=rng.normal(size=3),
                              survival_s=float(rng.random()), created_s=0.0)
             for i in range(3)]
    for cs in (cands, cands[:1], []):
        assert cdr.encode_candidates(10**9, 5 * 10**9, cs, (0.5, 0.1, 0.05)) == _ser(
            F.candidates(10**9, 5 * 10**9, cs, (0.5, 0.1, 0.05)), M.CANDIDATES)


def test_marker_array() -> None:
    rng = np.random.default_rng(4)
    specs = [
        dict(t_ns=11, ns="trajectory", mid=0, mtype=4, points=rng.normal(size=(9, 3)),
             scale=(0.02, 0, 0), rgba=(1.0, 0.45, 0.0, 0.9), lifetime_ns=123456789),
        dict(t_ns=11, ns="envelope/0", mid=3, mtype=2, position=rng.normal(size=3),
             scale=(0.3, 0.3, 0.3), rgba=(1.0, 0.6, 0.1, 0.15), lifetime_ns=5 * 10**9 + 7),
        dict(t_ns=2, ns="x", mid=-4, mtype=9, text="hello", frame_id="cam", action=2),
        dict(t_ns=0, ns="", mid=0, mtype=4, points=np.zeros((0, 3))),
    ]
    for k in range(len(specs) + 1):
        arr = cdr.MarkerArrayWriter()
        objs = []
        for s in specs[:k]:
            s = dict(s)
            t, ns, mid, ty = s.pop("t_ns"), s.pop("ns"), s.pop("mid"), s.pop("mtype")
            arr.add(t, ns, mid, ty, **s)
            objs.append(F.marker(t, ns, mid, ty, **s))
        assert arr.bytes() == _ser(F.marker_array(objs), M.MARKER_ARRAY)


def test_pose_stamped_read_from_bytes_matches_rosbags() -> None:
    from dodgelab.log import decode

    rng = np.random.default_rng(5)
    for frame in ("", "w", "world", "mocap_frame_12"):
        p, q = rng.normal(size=3), rng.normal(size=4)
        t = int(rng.integers(0, 2 * 10**18))
        data = _ser(F.pose_stamped(t, frame, p, q), M.POSE_STAMPED)
        got = decode.pose_stamped_cdr(data)
        want = decode.pose(F.ts.deserialize_cdr(data, M.POSE_STAMPED))
        assert got.t_ns == want[0]
        np.testing.assert_array_equal(got.p, want[1])
        np.testing.assert_array_equal(got.q, want[2])
        with pytest.raises(ValueError):
            decode.pose_stamped_cdr(data[:-1])


def test_frames_read_with_pose_bytes_equal_the_decoded_read() -> None:
    # the fast path (PoseStamped read from bytes) gives the same tracks and camera poses
    from pathlib import Path

    from dodgelab.log import open_recording
    from dodgelab.log import reader as R  # noqa: N812

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "smoke" / "smoke-0000.mcap"
    fast = open_recording(log).read(decode_rgb=False)
    orig = R.Recording._iter_mcap

    def slow(self, topics, limit_per_topic=None, header_only=False, pose_topics=frozenset()):
        return orig(self, topics, limit_per_topic, header_only)

    R.Recording._iter_mcap = slow  # type: ignore[method-assign]
    try:
        ref = open_recording(log).read(decode_rgb=False)
    finally:
        R.Recording._iter_mcap = orig  # type: ignore[method-assign]
    assert set(fast.tracks) == set(ref.tracks) and len(fast.tracks) >= 2
    for k in ref.tracks:
        np.testing.assert_array_equal(fast.tracks[k].t_ns, ref.tracks[k].t_ns)
        np.testing.assert_array_equal(fast.tracks[k].p, ref.tracks[k].p)
        np.testing.assert_array_equal(fast.tracks[k].q, ref.tracks[k].q)
    assert len(fast.frames) == len(ref.frames)
    for a, b in zip(fast.frames, ref.frames, strict=True):
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
    assert fast.stats == ref.stats


@pytest.mark.parametrize("frame", ["world", "", "wor", "a_longer_frame_name/x"])
def test_poses_in_bulk_equal_rosbags_message_by_message(frame: str) -> None:
    """Column-wise PoseStamped messages and Path elements (whatever the frame's length
    does to the layout) against rosbags' serializer."""
    rng = np.random.default_rng(len(frame))
    for n in (0, 1, 5):
        P = rng.normal(size=(n, 3))
        S = np.sort(rng.integers(0, 2 * 10**18, n)).tolist()
        q = rng.normal(size=4)
        got = cdr.encode_pose_stamped_many(S, P, frame, q)
        assert got == [_ser(F.pose_stamped(s, frame, p, q), M.POSE_STAMPED)
                       for s, p in zip(S, P, strict=True)]
        assert cdr.encode_path(987_654_321, P, S, frame) == _ser(
            F.path(987_654_321, P, S, frame), M.PATH)


@pytest.mark.parametrize("ns", ["envelope/0", "envelope/12", "e", ""])
def test_sphere_markers_in_bulk_equal_rosbags(ns: str) -> None:
    rng = np.random.default_rng(len(ns))
    for lead in (0, 1, 2):  # markers of other layouts before the bulk ones
        for n in (0, 1, 6):
            arr = cdr.MarkerArrayWriter()
            objs = []
            for k in range(lead):
                pts = rng.normal(size=(k + 2, 3))
                arr.add(9, "trajectory", k, 4, points=pts, scale=(0.02, 0, 0),
                        lifetime_ns=77)
                objs.append(F.marker(9, "trajectory", k, 4, points=pts, scale=(0.02, 0, 0),
                                     lifetime_ns=77))
            P, d = rng.normal(size=(n, 3)), rng.random(n)
            S = np.repeat(d[:, None], 3, axis=1)
            ids = list(range(3, 3 + n))
            arr.add_points(10**9 + 5, ns, ids, 2, P, S, rgba=(1.0, 0.6, 0.1, 0.15),
                           lifetime_ns=5 * 10**9 + 3)
            objs += [F.marker(10**9 + 5, ns, i, 2, position=p, scale=tuple(s),
                              rgba=(1.0, 0.6, 0.1, 0.15), lifetime_ns=5 * 10**9 + 3)
                     for i, p, s in zip(ids, P, S.tolist(), strict=True)]
            assert arr.bytes() == _ser(F.marker_array(objs), M.MARKER_ARRAY)
