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
