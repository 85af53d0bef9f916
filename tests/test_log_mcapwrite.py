"""Our MCAP chunk writer against mcap's own Writer (same bytes) and its readers."""

from __future__ import annotations

import io

import bagfactory as bf
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from dodgelab.log.mcapio import ScanState, scan_mcap
from dodgelab.log.mcapwrite import McapChunkWriter
from dodgelab.log.typestore import base_typestore, msgdef


def _calls() -> list[tuple]:
    """The calls a bag writer makes: schemas, channels, messages, metadata in between."""
    ts = base_typestore()
    out: list[tuple] = [("meta", "dodgelab.test", {"a": "1"})]
    schemas: dict[str, int] = {}
    channels: dict[str, int] = {}
    for i, (topic, ty, t, msg) in enumerate(bf.messages(n_frames=12)):
        if ty not in schemas:
            schemas[ty] = len(schemas) + 1
            out.append(("schema", ty, "ros2msg", msgdef(ts, ty).encode()))
        if topic not in channels:
            channels[topic] = len(channels) + 1
            out.append(("channel", topic, "cdr", schemas[ty]))
        out.append(("msg", channels[topic], t, bytes(ts.serialize_cdr(msg, ty)), t + 7))
        if i == 40:
            out.append(("meta", "mid", {"k": "v", "x": "y"}))
    return out


def _play(w, calls: list[tuple]) -> None:
    w.start(profile="ros2", library="dodgelab")
    for c in calls:
        if c[0] == "meta":
            w.add_metadata(c[1], c[2])
        elif c[0] == "schema":
            w.register_schema(c[1], c[2], c[3])
        elif c[0] == "channel":
            w.register_channel(c[1], c[2], c[3], metadata={})
        else:
            w.add_message(c[1], log_time=c[2], data=c[3], publish_time=c[4])
    w.finish()


@pytest.mark.parametrize("chunk_size", [1, 20_000, 1 << 20])
@pytest.mark.parametrize("compressed", [True, False])
def test_same_bytes_as_mcaps_writer(chunk_size: int, compressed: bool) -> None:
    calls = _calls()
    ref, ours = io.BytesIO(), io.BytesIO()
    _play(Writer(ref, chunk_size=chunk_size,
                 compression=CompressionType.ZSTD if compressed else CompressionType.NONE),
          calls)
    _play(McapChunkWriter(ours, chunk_size=chunk_size, zstd_level=3 if compressed else None),
          calls)
    assert ours.getvalue() == ref.getvalue()


def test_other_zstd_level_reads_back_the_same_messages(tmp_path) -> None:
    calls = _calls()
    p = tmp_path / "l1.mcap"
    with open(p, "wb") as f:
        _play(McapChunkWriter(f, chunk_size=20_000, zstd_level=1), calls)
    sent = [(c[1], c[2], c[3]) for c in calls if c[0] == "msg"]
    with open(p, "rb") as f:
        r = make_reader(f)
        got = [(ch.id, m.log_time, bytes(m.data))
               for _s, ch, m in r.iter_messages(log_time_order=False)]
        assert r.get_summary().statistics.message_count == len(sent)
        assert {m.name for m in r.iter_metadata()} == {"dodgelab.test", "mid"}
    assert got == sent
    st = ScanState()
    assert len(list(scan_mcap(p, st))) == len(sent) and st.complete and not st.damage
