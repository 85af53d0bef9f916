"""The MCAP scan's read-ahead (chunks of a trusted chunk index decompressed on a second
thread) changes nothing but speed: messages, damage reports and state equal a scan
without it, on an intact file and on files with damaged chunks, and stopping early
leaves no thread behind."""

from __future__ import annotations

import threading
from pathlib import Path

import bagfactory as bf
import numpy as np
import pytest

from dodgelab.log import mcapio
from dodgelab.log.mcapio import McapScan, ScanState, read_summary
from dodgelab.log.writer import McapBagWriter


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:  # noqa: ANN001
    p = tmp_path_factory.mktemp("readahead") / "small.mcap"
    with McapBagWriter(p, chunk_size=20_000) as w:
        for topic, ty, t, msg in bf.messages(n_frames=30):
            w.write(topic, ty, msg, t)
    return p


def _scan(path: Path, ahead: bool, monkeypatch: pytest.MonkeyPatch) -> tuple:
    with monkeypatch.context() as m:
        if not ahead:
            m.setattr(McapScan, "prefetch", lambda self, chunks: None)
        st = ScanState()
        scan = McapScan(path, st)
        msgs = [(c.id, mm.log_time, bytes(mm.data)) for c, mm in scan]
        used = scan.plan
    dmg = [(d.kind, d.offset, d.detail, d.skipped) for d in st.damage]
    return msgs, dmg, st.lost_chunks, st.messages, st.complete, len(used)


def _chunks(path: Path) -> list[tuple[int, int]]:
    import mmap

    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        s = read_summary(mm, len(mm))
        assert s.trusted
        return sorted(s.chunks.items())


def test_intact_file_same_with_and_without_read_ahead(small: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    a = _scan(small, True, monkeypatch)
    b = _scan(small, False, monkeypatch)
    assert a[:5] == b[:5]
    assert a[5] >= 2 and b[5] == 0  # the read-ahead ran in one and not the other
    assert a[3] > 50 and not a[1]


@pytest.mark.parametrize("seed", range(6))
def test_damaged_chunks_same_with_and_without_read_ahead(small: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch,
                                                         seed: int) -> None:
    """Bytes flipped inside indexed chunks (payload, CRC, size field): the summary stays
    trusted, the read-ahead meets the damage first, and the scan reports it the same."""
    rng = np.random.default_rng(seed)
    data = bytearray(small.read_bytes())
    chunks = _chunks(small)
    for k in rng.choice(len(chunks), size=min(3, len(chunks)), replace=False):
        off, n = chunks[int(k)]
        where = int(rng.choice([off + 33, off + 25, off + int(rng.integers(60, n - 1))]))
        data[where] ^= 1 << int(rng.integers(8))
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    a = _scan(p, True, monkeypatch)
    b = _scan(p, False, monkeypatch)
    assert a[:5] == b[:5]
    assert a[1], "the flips were reported"
    assert a[5] >= 2, "the summary stayed trusted and the read-ahead ran"


def test_stopping_early_leaves_no_read_ahead_thread(small: Path) -> None:
    before = {t.ident for t in threading.enumerate()}
    it = iter(McapScan(small, ScanState()))
    next(it)
    it.close()
    left = [t for t in threading.enumerate()
            if t.ident not in before and t.name.startswith("mcap-read-ahead")]
    assert not left
    assert mcapio.PREFETCH_DEPTH >= 1
