"""Keypoint-source registry: built-ins, entry points, ``module:Class``, errors; ``recorded``."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

from dodgelab.errors import UsageError
from dodgelab.perception.keypoints import (
    ENTRY_POINT_GROUP,
    KeypointSource,
    RecordedKeypoints,
    available_keypoint_sources,
    get_keypoint_source,
)
from dodgelab.perception.keypoints import registry as reg
from dodgelab.types import Keypoints2D, Person2D, RgbdFrame


class ConstantSource(KeypointSource):
    """A plugin: one person at a fixed spot."""

    name = "constant"

    def __init__(self, u: float = 1.0, v: float = 2.0) -> None:
        self.u, self.v, self.calls = u, v, 0

    def __call__(self, frame: RgbdFrame) -> Keypoints2D | None:
        self.calls += 1
        uv = np.tile([self.u, self.v], (17, 1))
        return Keypoints2D(frame.stamp_ns, [Person2D(0, uv, np.ones(17))])

    def reset(self) -> None:
        self.calls = 0


class DuckSource:
    """Not a subclass, but has the shape."""

    name = "duck"

    def __call__(self, frame):
        return None

    def reset(self):
        pass


class NotASource:
    pass


def broken_factory():
    raise AssertionError("never called")


def frame(keypoints=None):
    return RgbdFrame(stamp_ns=5, rgb=None, depth_m=None, camera=None, T_world_cam=None,
                     keypoints=keypoints)


@pytest.fixture
def fake_entry_points(monkeypatch):
    eps = [importlib.metadata.EntryPoint("constant_ep", f"{__name__}:ConstantSource",
                                         ENTRY_POINT_GROUP),
           importlib.metadata.EntryPoint("broken_ep", "no_such_module_xyz:Thing",
                                         ENTRY_POINT_GROUP)]
    real = importlib.metadata.entry_points

    def fake(**kw):
        if kw.get("group") == ENTRY_POINT_GROUP:
            return importlib.metadata.EntryPoints(eps)
        return real(**kw)

    monkeypatch.setattr(reg.importlib.metadata, "entry_points", fake)


def test_recorded_is_a_builtin_and_passes_the_logs_keypoints_through():
    src = get_keypoint_source("recorded")
    assert isinstance(src, RecordedKeypoints) and src.name == "recorded"
    kp = Keypoints2D(5, [Person2D(3, np.zeros((17, 2)), np.ones(17))], latency_ms=12.0)
    assert src(frame(kp)) is kp
    assert src(frame(None)) is None
    assert src(frame(Keypoints2D(5, []))) is None  # an empty message = no detection
    src.reset()


def test_rtmpose_by_name(tmp_path):
    pytest.importorskip("onnx")
    from dodgelab.perception.keypoints import testmodels as tm
    from dodgelab.perception.keypoints.rtmpose import RtmPoseSource

    p = tm.rtmpose_constant_model(tmp_path / "m.onnx", np.zeros(17), np.zeros(17))
    src = get_keypoint_source("rtmpose", pose_model=str(p), min_score=0.5)
    assert isinstance(src, RtmPoseSource) and src.min_score == 0.5 and src.name == "rtmpose"


def test_missing_and_unknown_options_are_usage_errors():
    with pytest.raises(UsageError, match="pose_model"):
        get_keypoint_source("rtmpose")
    with pytest.raises(UsageError, match="colour"):
        get_keypoint_source("recorded", colour="red")


def test_module_class_string():
    src = get_keypoint_source(f"{__name__}:ConstantSource", u=7.0)
    assert isinstance(src, ConstantSource) and src.u == 7.0
    assert src(frame()).persons[0].uv[0, 0] == 7.0
    duck = get_keypoint_source(f"{__name__}:DuckSource")
    assert duck.name == "duck"


def test_module_class_errors():
    with pytest.raises(UsageError, match="cannot import module 'no_such_pkg_q.mod'"):
        get_keypoint_source("no_such_pkg_q.mod:Cls")
    with pytest.raises(UsageError, match="no attribute 'Missing'"):
        get_keypoint_source(f"{__name__}:Missing")
    with pytest.raises(UsageError, match="is not a KeypointSource"):
        get_keypoint_source(f"{__name__}:NotASource")
    with pytest.raises(UsageError, match="package.module:Class"):
        get_keypoint_source(":Cls")


def test_entry_point_group(fake_entry_points):
    src = get_keypoint_source("constant_ep", v=9.0)
    assert isinstance(src, ConstantSource) and src.v == 9.0
    names = available_keypoint_sources()
    assert {"recorded", "rtmpose", "constant_ep"} <= set(names)
    with pytest.raises(UsageError, match="failed to load"):
        get_keypoint_source("broken_ep")


def test_unknown_name_lists_the_known_ones(fake_entry_points):
    with pytest.raises(UsageError) as e:
        get_keypoint_source("openpose")
    msg = str(e.value)
    assert "'openpose'" in msg and "recorded" in msg and "rtmpose" in msg
    assert "constant_ep" in msg and "\n" not in msg
