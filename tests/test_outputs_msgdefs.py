"""outputs.mcap's schema texts are committed (no type store at write time) and stay equal
to what rosbags' stock store with dodgelab_msgs generates."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from test_export_outputs import make_trace

from dodgelab.export import outputs_mcap as om
from dodgelab.log import writer
from dodgelab.log.typestore import base_typestore, msgdef


def test_committed_msgdefs_equal_rosbags_store() -> None:
    ts = base_typestore()
    got = om.output_msgdefs()
    types = {t for _, t in om.TOPICS + om.BALL_TOPICS}
    assert set(got) == types
    for t in types:
        assert got[t] == msgdef(ts, t), t
    # the file is exactly what render_msgdefs writes (regenerate with
    # MSGDEFS_FILE.write_text(render_msgdefs()) after changing a .msg file)
    assert om.MSGDEFS_FILE.read_text(encoding="utf-8") == om.render_msgdefs()


def test_writing_outputs_builds_no_typestore(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*a: object, **k: object) -> None:
        raise AssertionError("outputs.mcap built a type store")

    monkeypatch.setattr(writer, "base_typestore", boom)
    path = om.write_outputs_mcap(make_trace(), tmp_path / "outputs.mcap")
    ts = base_typestore()
    with path.open("rb") as f:
        schemas = make_reader(f).get_summary().schemas.values()
        assert {s.name for s in schemas} == {t for _, t in om.TOPICS}
        for s in schemas:
            assert s.encoding == "ros2msg"
            assert s.data.decode() == msgdef(ts, s.name)


def test_writer_without_msgdefs_uses_the_store(tmp_path: Path) -> None:
    with writer.McapBagWriter(tmp_path / "a.mcap", msgdefs={"std_msgs/msg/Float64": "x"}) as w:
        w.channel("/a", "std_msgs/msg/Float64")
        w.channel("/b", "std_msgs/msg/String")
    with (tmp_path / "a.mcap").open("rb") as f:
        got = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    assert got == {"std_msgs/msg/Float64": "x",
                   "std_msgs/msg/String": msgdef(base_typestore(), "std_msgs/msg/String")}
