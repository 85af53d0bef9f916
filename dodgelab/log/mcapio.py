"""Robust sequential MCAP scanning: every complete message, even from damaged files.

:func:`scan_mcap` reads an MCAP file record by record (``mcap``'s StreamReader with
chunks emitted raw), decompresses and CRC-checks each chunk itself, and so can

- recover every complete message of a truncated file (no summary or footer) and
  say how many and at which byte offset it stopped;
- skip a corrupt chunk (bad CRC, undecodable compression), report it and go on
  (``strict=True`` raises instead).

Messages are yielded in log-time order as long as chunk start times do not go
backwards (true for every rosbag2/ros2 bag recorder); within a chunk they are sorted.
"""

from __future__ import annotations

import heapq
import io
import mmap
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema, Statistics

from dodgelab.errors import DamagedRecordingError, NotARecordingError

try:  # ISA-L's CRC-32 is ~10x zlib's; same polynomial, same values
    from isal.isal_zlib import crc32 as _crc32
except ImportError:  # pragma: no cover - isal is a dependency, zlib the fallback
    _crc32 = zlib.crc32

crc32: Callable[[bytes | memoryview], int] = _crc32

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Damage:
    """One problem found while scanning: ``kind`` is ``truncated``, ``corrupt_chunk`` or
    ``garbled_length`` (a chunk read with the length its index gives)."""

    kind: str
    offset: int
    detail: str


@dataclass
class ScanState:
    """What a scan learnt besides the messages (filled while iterating)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    statistics: Statistics | None = None
    damage: list[Damage] = field(default_factory=list)
    messages: int = 0
    complete: bool = False  # footer reached
    stopped_at: int | None = None  # byte offset where reading stopped early
    file_size: int = 0
    lost_channels: set[int] = field(default_factory=set)

    @property
    def damaged(self) -> bool:
        return bool(self.damage)

    def summary_line(self) -> str:
        """One line describing damage, or '' when the file is intact."""
        parts = []
        trunc = [d for d in self.damage if d.kind == "truncated"]
        bad = [d for d in self.damage if d.kind == "corrupt_chunk"]
        if trunc:
            parts.append(f"truncated at byte {trunc[0].offset} of {self.file_size} "
                         f"({trunc[0].detail})")
        if bad:
            offs = ", ".join(str(d.offset) for d in bad[:5])
            parts.append(f"{len(bad)} corrupt chunk(s) skipped at byte(s) {offs}")
        fixed = [d for d in self.damage if d.kind == "garbled_length"]
        if fixed:
            offs = ", ".join(str(d.offset) for d in fixed[:5])
            parts.append(f"{len(fixed)} chunk(s) with a garbled length field at byte(s) {offs},"
                         " read with the chunk index's length")
        if not parts:
            return ""
        return "; ".join(parts) + f"; recovered {self.messages} complete message(s)"


def _unknown_channel(state: ScanState, cid: int, pos: int) -> None:
    """A message whose channel record was lost (in a corrupt chunk): skipped, reported once."""
    if cid not in state.lost_channels:
        state.lost_channels.add(cid)
        state.damage.append(Damage("corrupt_chunk", pos, f"messages of channel {cid} skipped: "
                                   "its channel record was in a corrupt chunk"))


def is_mcap(path: Path) -> bool:
    """True when ``path`` starts with the MCAP magic."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == MAGIC
    except OSError:
        return False


@dataclass
class ChunkHead:
    """The fixed fields of a Chunk record (its payload is left in place)."""

    message_start_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data_start: int  # absolute byte offset of the compressed payload


_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, len(compression)


def _chunk_head(mm: mmap.mmap, pos: int) -> ChunkHead:
    """Parse the Chunk record at ``pos`` (already checked by :func:`_plausible_chunk`)."""
    start, _end, usize, crc, clen = _CHUNK_HEAD.unpack_from(mm, pos + 9)
    comp = bytes(mm[pos + 9 + 32: pos + 9 + 32 + clen]).decode()
    return ChunkHead(start, usize, crc, comp, pos + 9 + 32 + clen + 8)


def _decompress(head: ChunkHead, payload: memoryview,
                zstd: zstandard.ZstdDecompressor) -> bytes:
    """The chunk's records as new bytes (never a view of ``payload``)."""
    if head.compression == "zstd":
        return zstd.decompress(payload, max_output_size=head.uncompressed_size)
    if head.compression == "lz4":
        import lz4.frame  # optional dependency of mcap

        return lz4.frame.decompress(payload)
    if head.compression == "":
        return bytes(payload)
    raise ValueError(f"unsupported chunk compression {head.compression!r}")


def read_chunk(mm: mmap.mmap, pos: int, end: int,
               zstd: zstandard.ZstdDecompressor) -> tuple[ChunkHead, bytes]:
    """Decompress and CRC-check the chunk record ``mm[pos:end]`` straight from the map.

    Raises ``ValueError`` (or a decompressor error) when the chunk is corrupt.
    """
    head = _chunk_head(mm, pos)
    with memoryview(mm) as whole, whole[head.data_start:end] as payload:
        data = _decompress(head, payload, zstd)
    if len(data) != head.uncompressed_size:
        raise ValueError("decompressed size differs from the chunk header")
    if head.uncompressed_crc and crc32(data) != head.uncompressed_crc:
        raise ValueError("CRC mismatch")
    return head, data


_RECORDS = {
    0x01: "header", 0x02: Footer, 0x03: Schema, 0x04: Channel, 0x05: Message, 0x06: Chunk,
    0x07: "message_index", 0x08: "chunk_index", 0x09: "attachment",
    0x0A: "attachment_index", 0x0B: Statistics, 0x0C: Metadata, 0x0D: "metadata_index",
    0x0E: "summary_offset", 0x0F: "data_end",
}
_COMPRESSIONS = (b"zstd", b"lz4", b"")


_MSG_HEAD = struct.Struct("<HIQQ")


def _chunk_records(data: bytes, prefix: bool = False) -> list[Schema | Channel | Message]:
    """Split a decompressed chunk into records; message payloads are zero-copy views.

    ``prefix``: ``data`` is the start of a chunk cut by a truncation; the records that
    end inside it are returned and the incomplete last one is dropped."""
    out: list[Schema | Channel | Message] = []
    view = memoryview(data)
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            if prefix:
                break
            raise ValueError("chunk ends inside a record header")
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        start, end = pos + 9, pos + 9 + length
        if end > n:
            if prefix:
                break
            raise ValueError("chunk record runs past the chunk")
        if op == 0x05:
            cid, seq, log_time, pub = _MSG_HEAD.unpack_from(data, start)
            out.append(Message(channel_id=cid, log_time=log_time, data=view[start + 22:end],
                               publish_time=pub, sequence=seq))
        elif op in (0x03, 0x04):
            body = ReadDataStream(io.BytesIO(data[start:end]))
            out.append(Schema.read(body) if op == 0x03 else Channel.read(body))
        pos = end
    return out


def _cut_chunk(mm: mmap.mmap, pos: int, size: int) -> list[Schema | Channel | Message]:
    """The complete records at the start of a Chunk record cut off by the end of the
    file (a truncated copy): what its compressed prefix decompresses to, as far as
    whole records go. Empty when even the chunk header is cut, the compression is not
    zstd or none, or the prefix does not decompress."""
    if pos + 9 + 32 > size:
        return []
    (clen,) = struct.unpack_from("<I", mm, pos + 9 + 28)
    if clen > 8 or pos + 9 + 32 + clen + 8 > size:
        return []
    head = _chunk_head(mm, pos)
    with memoryview(mm) as whole, whole[head.data_start:size] as payload:
        try:
            if head.compression == "zstd":
                data = zstandard.ZstdDecompressor().decompressobj().decompress(payload)
            elif head.compression == "":
                data = bytes(payload)
            else:
                return []
        except zstandard.ZstdError:
            return []
    try:
        return _chunk_records(data[: head.uncompressed_size], prefix=True)
    except Exception:  # noqa: BLE001 - an unparsable prefix recovers nothing
        return []


def _plausible_chunk(mm: mmap.mmap, pos: int, size: int, length: int | None = None) -> bool:
    """Does a Chunk record (of ``length``, default: its length field) plausibly start at
    ``pos``? (for resynchronising)"""
    if pos + 9 + 32 > size or mm[pos] != 0x06:
        return False
    if length is None:
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
    if pos + 9 + length > size or length < 32:
        return False
    (clen,) = struct.unpack_from("<I", mm, pos + 9 + 28)
    if clen > 8:
        return False
    comp = bytes(mm[pos + 9 + 32: pos + 9 + 32 + clen])
    if comp not in _COMPRESSIONS:
        return False
    (dlen,) = struct.unpack_from("<Q", mm, pos + 9 + 32 + clen)
    return 32 + clen + 8 + dlen == length


_FOOTER_LEN = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc


def _footer_ok(mm: mmap.mmap, size: int) -> bool:
    """Does the file end with a Footer record and the closing magic (not truncated)?"""
    f = size - 8 - _FOOTER_LEN
    return (f >= 8 and mm[size - 8:size] == MAGIC and mm[f] == 0x02
            and struct.unpack_from("<Q", mm, f + 1)[0] == 20)


def _chunk_lengths(mm: mmap.mmap, size: int) -> dict[int, int]:
    """``{chunk_start_offset: chunk_length}`` from the summary's Chunk Index records
    (whole record lengths, opcode and length field included) of a file whose footer is
    intact (:func:`_footer_ok`); empty when it has no summary or a garbled one."""
    f = size - 8 - _FOOTER_LEN
    (start,) = struct.unpack_from("<Q", mm, f + 9)
    if start < 8 or start >= f:
        return {}
    out: dict[int, int] = {}
    pos = start
    while pos + 9 <= f:
        op = mm[pos]
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
        if pos + 9 + length > f:
            return {}  # a garbled summary: trust none of it
        if op == 0x08 and length >= 32:
            off, n = struct.unpack_from("<QQ", mm, pos + 9 + 16)
            if 8 <= off < start and n >= 9 + 32 and off + n <= start:
                out[off] = n
        pos += 9 + length
    return out


def scan_mcap(path: str | Path, state: ScanState, topics: set[str] | None = None,
              strict: bool = False) -> Iterator[tuple[Channel, Message]]:
    """Yield ``(channel, message)`` for every complete message (of ``topics`` if given).

    ``state`` is filled as the scan goes (schemas, channels, metadata, damage). The
    record framing is walked here (opcode, length) so that every problem has an exact
    byte offset: a record running past the end of a file without its footer is a
    truncation; an unknown opcode, a garbled record length or a chunk that fails to
    decompress or to match its CRC is corruption, after which the scan resynchronises
    on the next plausible chunk. A chunk whose length field disagrees with the
    summary's chunk index is read with the index's length (its CRC still decides).
    """
    path = Path(path)
    size = state.file_size = path.stat().st_size
    heap: list[tuple[int, int, int, Message]] = []
    seq = 0
    wanted_cids: set[int] = set()

    def want(cid: int) -> bool:
        if topics is None or cid in wanted_cids:
            return True
        ch = state.channels.get(cid)
        if ch is not None and ch.topic in topics:
            wanted_cids.add(cid)
            return True
        return False

    def damage(kind: str, pos: int, detail: str) -> None:
        state.damage.append(Damage(kind, pos, detail))
        if strict:
            what = "truncated" if kind == "truncated" else "corrupt data"
            raise DamagedRecordingError(
                f"{path}: {what} at byte {pos} ({detail}); rerun without --strict to "
                "recover the complete messages")

    if size < 8:
        raise NotARecordingError(f"{path} is not an MCAP file (too short)")
    zstd = zstandard.ZstdDecompressor()
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[:8] != MAGIC:
            raise NotARecordingError(f"{path} is not an MCAP file (bad magic)")
        footer = _footer_ok(mm, size)
        indexed = _chunk_lengths(mm, size) if footer else {}

        def resync(p: int) -> int:
            """The next offset after ``p`` where a chunk plausibly starts (or the end)."""
            nxt = p + 1
            while nxt < size and not _plausible_chunk(mm, nxt, size):
                nxt = mm.find(b"\x06", nxt + 1)
                if nxt < 0:
                    return size
            return min(nxt, size)

        def take(records: list[Schema | Channel | Message]) -> int:
            """Queue a chunk's messages (log-time heap) and learn its schemas and
            channels; returns how many messages it held."""
            nonlocal seq
            n = 0
            for r in records:
                if isinstance(r, Message):
                    n += 1
                    if want(r.channel_id):
                        heapq.heappush(heap, (r.log_time, seq, r.channel_id, r))
                        seq += 1
                elif isinstance(r, Schema):
                    state.schemas[r.id] = r
                else:
                    state.channels[r.id] = r
            return n

        pos = 8
        while pos < size:
            if pos + 9 > size:
                state.stopped_at = pos
                damage("truncated", pos, "file ends inside a record header: no summary "
                       "or footer")
                break
            op = mm[pos]
            (length,) = struct.unpack_from("<Q", mm, pos + 1)
            kind = _RECORDS.get(op)
            end = pos + 9 + length
            if op == 0x06 and pos in indexed and end != pos + indexed[pos]:
                damage("garbled_length", pos, f"chunk length field garbled ({length} bytes, "
                       f"the chunk index says {indexed[pos] - 9}); read with the index's")
                length = indexed[pos] - 9
                end = pos + indexed[pos]
            if kind is not None and end > size:
                if not footer:
                    state.stopped_at = pos
                    n_cut = take(_cut_chunk(mm, pos, size)) if kind is Chunk else 0
                    if kind is Chunk:
                        damage("truncated", pos, f"file ends inside a chunk, {n_cut} complete "
                               "message(s) read from its start (not CRC-checked); no summary "
                               "or footer")
                    else:
                        damage("truncated", pos, "file ends inside a record: no summary or "
                               "footer")
                    break
                nxt = resync(pos)
                damage("corrupt_chunk", pos, f"record length {length} runs past the end of "
                       f"a file that has its footer: a garbled length; skipped {nxt - pos} "
                       "bytes")
                pos = nxt
                continue
            if kind is None:
                nxt = resync(pos)
                damage("corrupt_chunk", pos, f"garbled record (opcode 0x{op:02x}); skipped "
                       f"{nxt - pos} bytes")
                pos = nxt
                continue
            if kind is Chunk:
                if not _plausible_chunk(mm, pos, size, length):
                    nxt = pos + indexed[pos] if pos in indexed else resync(pos)
                    damage("corrupt_chunk", pos, "chunk header inconsistent with its length; "
                           f"skipped {nxt - pos} bytes")
                    pos = nxt
                    continue
                try:
                    head, data = read_chunk(mm, pos, end, zstd)
                    inner = _chunk_records(data)
                except Exception as exc:  # noqa: BLE001 - any decode failure = corrupt chunk
                    damage("corrupt_chunk", pos, f"chunk skipped: {exc}"[:80])
                    pos = end
                    continue
                pos = end
                # Everything older than this chunk's start can go out.
                while heap and heap[0][0] < head.message_start_time:
                    _, _, cid, m = heapq.heappop(heap)
                    if cid not in state.channels:
                        _unknown_channel(state, cid, pos)
                        continue
                    state.messages += 1
                    yield state.channels[cid], m
                take(inner)
                continue
            body = ReadDataStream(io.BytesIO(mm[pos + 9:end]))
            try:
                if kind is Message:
                    rec = Message.read(body, length)
                elif isinstance(kind, str):
                    rec = None
                else:
                    rec = kind.read(body)
            except Exception as exc:  # noqa: BLE001 - an unparsable record is corruption
                damage("corrupt_chunk", pos, f"unreadable record: {exc}"[:80])
                pos = end
                continue
            pos = end
            if isinstance(rec, Schema):
                state.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                state.channels[rec.id] = rec
            elif isinstance(rec, Message):
                if want(rec.channel_id):
                    heapq.heappush(heap, (rec.log_time, seq, rec.channel_id, rec))
                    seq += 1
            elif isinstance(rec, Metadata):
                state.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Statistics):
                state.statistics = rec
            elif isinstance(rec, Footer):
                state.complete = True
                break
        if not state.complete and not any(d.kind == "truncated" for d in state.damage):
            state.stopped_at = pos
            damage("truncated", pos, "file ends between records: no footer")
    while heap:
        _, _, cid, m = heapq.heappop(heap)
        if cid not in state.channels:
            _unknown_channel(state, cid, state.file_size)
            continue
        state.messages += 1
        yield state.channels[cid], m
