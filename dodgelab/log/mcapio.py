"""Robust sequential MCAP scanning: every complete message, even from damaged files.

:func:`scan_mcap` walks an MCAP file record by record itself, decompresses and
CRC-checks each chunk, and so can

- recover every complete message of a truncated file (no summary or footer) and
  say how many and at which byte offset it stopped, including the whole messages at
  the start of the chunk the cut falls in (zstd, lz4 or uncompressed);
- treat a record whose opcode or length is implausible (an unknown opcode, a record
  in the wrong section, fields that do not fill its length exactly, a length past the
  end of a file that has its footer) as corruption: the scan resynchronises on the
  next valid record (a chunk whose CRC matches, a record the summary's indexes
  point to) and reports the bytes it skipped and the chunks it lost;
- trust the summary section only when its CRC (the footer's) matches and its records
  chain exactly to the footer; a trusted chunk index then gives every chunk's offset
  and length, so a garbled chunk opcode or length field costs nothing;
- skip a corrupt chunk (bad CRC, undecodable compression), report it and go on
  (``strict=True`` raises instead).

Messages are yielded in log-time order as long as chunk start times do not go
backwards (true for every rosbag2/ros2 bag recorder); within a chunk they are sorted.
"""

from __future__ import annotations

import bisect
import heapq
import io
import mmap
import re
import struct
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Message, Metadata, Schema, Statistics

from dodgelab.errors import DamagedRecordingError, NotARecordingError

try:  # ISA-L's CRC-32 is ~10x zlib's; same polynomial, same values
    from isal.isal_zlib import crc32 as _crc32
except ImportError:  # pragma: no cover - isal is a dependency, zlib the fallback
    _crc32 = zlib.crc32

crc32: Callable[[bytes | memoryview], int] = _crc32

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Damage:
    """One problem found while scanning.

    ``kind``: ``truncated``; ``corrupt_chunk`` (a chunk lost: bad CRC, undecodable, or
    its header garbled); ``garbled_record`` (a record with an implausible opcode or
    length: the scan skipped ``skipped`` bytes to the next valid record);
    ``garbled_length`` / ``garbled_header`` (a chunk read whole by the chunk index or
    its CRC-checked content although a header field is wrong); ``bad_summary`` (the
    summary section failed its CRC or framing and was ignored)."""

    kind: str
    offset: int
    detail: str
    skipped: int = 0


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
    lost_chunks: list[int] = field(default_factory=list)  # byte offsets of lost chunks
    lost_indexed_messages: int = 0  # messages the lost chunks held, per their indexes
    skipped_bytes: int = 0  # bytes skipped while resynchronising

    @property
    def damaged(self) -> bool:
        return bool(self.damage)

    def add(self, other: ScanState) -> None:
        """Add the damage and counts of ``other`` (another file of the same bag)."""
        self.damage.extend(other.damage)
        self.messages += other.messages
        self.file_size += other.file_size
        self.lost_channels |= other.lost_channels
        self.lost_chunks.extend(other.lost_chunks)
        self.lost_indexed_messages += other.lost_indexed_messages
        self.skipped_bytes += other.skipped_bytes
        self.metadata.update(other.metadata)

    def summary_line(self) -> str:
        """One line describing damage, or '' when the file is intact."""
        parts = []
        trunc = [d for d in self.damage if d.kind == "truncated"]
        if trunc:
            parts.append(f"truncated at byte {trunc[0].offset} of {self.file_size} "
                         f"({trunc[0].detail})")
        if any(d.kind == "bad_summary" for d in self.damage):
            parts.append("summary section ignored (" + next(
                d.detail for d in self.damage if d.kind == "bad_summary") + ")")
        if self.lost_chunks:
            offs = ", ".join(str(o) for o in self.lost_chunks[:5])
            more = ", ..." if len(self.lost_chunks) > 5 else ""
            held = (f", holding {self.lost_indexed_messages} message(s) per their indexes"
                    if self.lost_indexed_messages else "")
            parts.append(f"{len(self.lost_chunks)} corrupt chunk(s) lost at byte(s) "
                         f"{offs}{more}{held}")
        garbled = [d for d in self.damage if d.kind == "garbled_record"]
        if garbled:
            offs = ", ".join(str(d.offset) for d in garbled[:5])
            parts.append(f"{len(garbled)} garbled record(s) at byte(s) {offs}")
        if self.skipped_bytes:
            parts.append(f"skipped {self.skipped_bytes} byte(s) resynchronising")
        fixed = [d for d in self.damage if d.kind in ("garbled_length", "garbled_header")]
        if fixed:
            offs = ", ".join(str(d.offset) for d in fixed[:5])
            parts.append(f"{len(fixed)} chunk(s) with a garbled length or header field at "
                         f"byte(s) {offs}, read whole (the chunk index's length, CRC "
                         "checked)")
        if self.lost_channels:
            parts.append(f"messages of {len(self.lost_channels)} channel(s) skipped: their "
                         "channel records were in a lost chunk")
        other = [d for d in self.damage if d.kind == "corrupt_chunk"
                 and d.offset not in self.lost_chunks and "channel record" not in d.detail]
        if other:
            parts.append("; ".join(d.detail for d in other[:3]))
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


# -- record layouts (the MCAP spec) ---------------------------------------------------

_OPS = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message",
    0x06: "chunk", 0x07: "message_index", 0x08: "chunk_index", 0x09: "attachment",
    0x0A: "attachment_index", 0x0B: "statistics", 0x0C: "metadata",
    0x0D: "metadata_index", 0x0E: "summary_offset", 0x0F: "data_end",
}
_DATA_ONLY = {"chunk", "message_index", "attachment", "metadata", "message"}
_SUMMARY_ONLY = {"chunk_index", "attachment_index", "statistics", "metadata_index",
                 "summary_offset"}
_COMPRESSIONS = (b"zstd", b"lz4", b"")
_FIXED = {"data_end", "summary_offset", "message_index", "header"}  # no extra bytes allowed

# field layouts: ints by width, "s" a uint32-prefixed string or byte array, "m" a
# uint32-prefixed map of fixed-size entries (entry size follows), "M" a uint32-prefixed
# map<string, string>, "B" a uint64-prefixed byte array
_LAYOUT: dict[str, tuple] = {
    "header": ("s", "s"),
    "footer": (8, 8, 4),
    "schema": (2, "s", "s", "s"),
    "channel": (2, 2, "s", "s", "M"),
    "message_index": (2, ("m", 16)),
    "chunk_index": (8, 8, 8, 8, ("m", 10), 8, "s", 8, 8),
    "attachment": (8, 8, "s", "s", "B", 4),
    "attachment_index": (8, 8, 8, 8, 8, "s", "s"),
    "statistics": (8, 2, 4, 4, 4, 4, 8, 8, ("m", 10)),
    "metadata": ("s", "M"),
    "metadata_index": (8, 8, "s"),
    "summary_offset": (1, 8, 8),
    "data_end": (4,),
}


def _string_map_ok(buf, p: int, end: int) -> bool:
    while p < end:
        for _ in range(2):
            if p + 4 > end:
                return False
            (n,) = struct.unpack_from("<I", buf, p)
            p += 4 + n
            if p > end:
                return False
    return p == end


def _fields_len(buf, start: int, end: int, layout: tuple) -> int | None:
    """Bytes the fields of ``layout`` take from ``buf[start:end]``, or None when they do
    not fit (a length prefix running past ``end``, a map not made of whole entries)."""
    p = start
    for f in layout:
        if isinstance(f, int):
            p += f
        elif f == "B":
            if p + 8 > end:
                return None
            (n,) = struct.unpack_from("<Q", buf, p)
            p += 8 + n
        else:
            if p + 4 > end:
                return None
            (n,) = struct.unpack_from("<I", buf, p)
            if isinstance(f, tuple) and n % f[1]:
                return None
            if f == "M" and not _string_map_ok(buf, p + 4, min(p + 4 + n, end)):
                return None
            p += 4 + n
        if p > end:
            return None
    return p - start


def _opcode_ok(buf, q: int, size: int) -> bool:
    """Could a record start at ``q``: a known opcode and a length that fits the file?"""
    if q + 9 > size:
        return False
    op = buf[q]
    if op not in _OPS and op < 0x80:
        return False
    (n,) = struct.unpack_from("<Q", buf, q + 1)
    return q + 9 + n <= size


#: the non-chunk records the scan reads (the others it only checks)
_PARSED = {"message", "schema", "channel", "metadata", "statistics"}


def _record_problem(buf, pos: int, kind: str, length: int, size: int) -> str | None:
    """Why the non-chunk record ``kind`` of ``length`` at ``pos`` is implausible (None: it
    is fine): its fields must fill its length exactly, or leave extra bytes (fields a
    later spec version adds) only when a plausible record follows."""
    start, end = pos + 9, pos + 9 + length
    if kind == "message_index" and length >= 6:  # the common case: channel id, one map
        (n,) = struct.unpack_from("<I", buf, start + 2)
        if n % 16 == 0 and length == 6 + n:
            return None  # what _fields_len finds for fields that fill it exactly
    if kind == "message":
        return None if length >= 22 else f"message record of {length} bytes (< 22)"
    if kind == "footer":
        return None if length == 20 else f"footer of {length} bytes (not 20)"
    used = _fields_len(buf, start, end, _LAYOUT[kind])
    if used is None:
        return f"{kind} record's fields do not fit its length {length}"
    if used < length and (kind in _FIXED or not (end == size or _opcode_ok(buf, end, size))):
        return f"{kind} record's fields take {used} of its {length} bytes"
    if kind == "attachment":
        (crc,) = struct.unpack_from("<I", buf, start + used - 4)
        if crc and crc32(buf[start:start + used - 4]) != crc:
            return "attachment CRC mismatch"
    return None


@dataclass
class ChunkHead:
    """The fixed fields of a Chunk record (its payload is left in place)."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data_start: int  # absolute byte offset of the compressed payload


_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, len(compression)


def _chunk_head(mm, pos: int) -> ChunkHead:
    """Parse the Chunk record at ``pos`` (already checked by :func:`_plausible_chunk`)."""
    start, end, usize, crc, clen = _CHUNK_HEAD.unpack_from(mm, pos + 9)
    comp = bytes(mm[pos + 9 + 32: pos + 9 + 32 + clen]).decode()
    return ChunkHead(start, end, usize, crc, comp, pos + 9 + 32 + clen + 8)


def _decompress(head: ChunkHead, payload: memoryview,
                zstd: zstandard.ZstdDecompressor) -> bytes:
    """The chunk's records as new bytes (never a view of ``payload``)."""
    if head.compression == "zstd":
        try:
            known = zstandard.frame_content_size(payload)
        except zstandard.ZstdError as exc:
            raise ValueError(f"not a zstd frame ({exc})") from None
        if known >= 0:  # the frame says its size: the header's field is not needed
            return zstd.decompress(payload)
        if head.uncompressed_size > max(1 << 28, 1024 * len(payload)):
            raise ValueError("implausible uncompressed size")
        return zstd.decompress(payload, max_output_size=head.uncompressed_size)
    if head.compression == "lz4":
        import lz4.frame  # optional dependency of mcap

        return lz4.frame.decompress(payload)
    if head.compression == "":
        return bytes(payload)
    raise ValueError(f"unsupported chunk compression {head.compression!r}")


def read_chunk(mm, pos: int, end: int,
               zstd: zstandard.ZstdDecompressor) -> tuple[ChunkHead, bytes]:
    """Decompress and CRC-check the chunk record ``mm[pos:end]`` straight from the map.

    Raises ``ValueError`` (or a decompressor error) when the chunk is corrupt. The CRC
    decides: a chunk whose uncompressed-size field is garbled but whose content matches
    its CRC is good (the caller compares the size).
    """
    head = _chunk_head(mm, pos)
    with memoryview(mm) as whole, whole[head.data_start:end] as payload:
        data = _decompress(head, payload, zstd)
    if head.uncompressed_crc:
        if crc32(data) != head.uncompressed_crc:
            raise ValueError("CRC mismatch")
    elif len(data) != head.uncompressed_size:
        raise ValueError("decompressed size differs from the chunk header")
    return head, data


#: chunks of a trusted chunk index read ahead of the scan (:meth:`McapScan.prefetch`)
PREFETCH_DEPTH = 2


def _chunk_or_error(mm, pos: int, end: int,
                    zstd: zstandard.ZstdDecompressor) -> tuple[ChunkHead, bytes] | Exception:
    """:func:`read_chunk`, or the exception that says why the bytes are not a chunk."""
    try:
        return read_chunk(mm, pos, end, zstd)
    except Exception as exc:  # noqa: BLE001 - any decode failure = corrupt chunk
        return exc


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
            if length < 22:
                raise ValueError("message record shorter than its fields")
            cid, seq, log_time, pub = _MSG_HEAD.unpack_from(data, start)
            out.append(Message(channel_id=cid, log_time=log_time, data=view[start + 22:end],
                               publish_time=pub, sequence=seq))
        elif op in (0x03, 0x04):
            body = ReadDataStream(io.BytesIO(data[start:end]))
            out.append(Schema.read(body) if op == 0x03 else Channel.read(body))
        pos = end
    return out


def _cut_chunk(mm, pos: int, size: int) -> list[Schema | Channel | Message]:
    """The complete records at the start of a Chunk record cut off by the end of the
    file (a truncated copy): what its compressed prefix decompresses to (zstd, lz4 or
    none), as far as whole records go. Empty when even the chunk header is cut, the
    compression is unknown, or the prefix does not decompress."""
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
            elif head.compression == "lz4":
                import lz4.frame

                data = lz4.frame.LZ4FrameDecompressor().decompress(payload)
            elif head.compression == "":
                data = bytes(payload)
            else:
                return []
        except Exception:  # noqa: BLE001 - an undecodable prefix recovers nothing
            return []
    try:
        return _chunk_records(data[: head.uncompressed_size], prefix=True)
    except Exception:  # noqa: BLE001 - an unparsable prefix recovers nothing
        return []


def _plausible_chunk(mm, pos: int, size: int, length: int | None = None) -> bool:
    """Does a Chunk record (of ``length``, default: its length field) plausibly start at
    ``pos``? Its header's compression name and payload length must agree with the
    record length. (Given ``length`` from the chunk index, the opcode is not looked at.)"""
    if pos + 9 + 32 > size or (length is None and mm[pos] != 0x06):
        return False
    if length is None:
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
    if pos + 9 + length > size or length < 32 + 8:
        return False
    (clen,) = struct.unpack_from("<I", mm, pos + 9 + 28)
    if clen > 8 or 32 + clen + 8 > length:
        return False
    comp = bytes(mm[pos + 9 + 32: pos + 9 + 32 + clen])
    if comp not in _COMPRESSIONS:
        return False
    (dlen,) = struct.unpack_from("<Q", mm, pos + 9 + 32 + clen)
    return 32 + clen + 8 + dlen == length


def _chunk_comp_ok(mm, pos: int, length: int) -> bool:
    """Are the compression fields of the chunk at ``pos`` (record ``length``) sane?"""
    if pos + 9 + 32 > len(mm):
        return False
    (clen,) = struct.unpack_from("<I", mm, pos + 9 + 28)
    return clen <= 8 and 32 + clen + 8 <= length and bytes(
        mm[pos + 9 + 32: pos + 9 + 32 + clen]) in _COMPRESSIONS


_FOOTER_LEN = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc


def _footer_ok(mm, size: int) -> bool:
    """Does the file end with a Footer record and the closing magic (not truncated)?"""
    f = size - 8 - _FOOTER_LEN
    return (f >= 8 and mm[size - 8:size] == MAGIC and mm[f] == 0x02
            and struct.unpack_from("<Q", mm, f + 1)[0] == 20)


@dataclass
class Summary:
    """What the summary section says, once checked (:func:`read_summary`).

    ``status``: ``ok`` (CRC matches, or is absent and every record parses and chains
    exactly to the footer), ``absent`` (the footer says there is none), ``bad`` (failed:
    ``detail`` says why) or ``no_footer``."""

    status: str
    detail: str = ""
    start: int = 0
    chunks: dict[int, int] = field(default_factory=dict)  # offset -> record length
    metadata: dict[int, int] = field(default_factory=dict)  # offset -> record length
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None

    @property
    def trusted(self) -> bool:
        return self.status == "ok"


def read_summary(mm, size: int) -> Summary:
    """Check and parse the summary section of the mapped file ``mm`` (``size`` bytes).

    Its CRC (the footer's ``summary_crc``: every byte from the summary's start through
    the footer's ``summary_offset_start``) must match when it is non-zero, and its
    records must be summary records whose fields fill their lengths, chaining exactly
    to the footer; nothing of a summary that fails is used."""
    if not _footer_ok(mm, size):
        return Summary("no_footer")
    f = size - 8 - _FOOTER_LEN
    start, off_start, crc = struct.unpack_from("<QQI", mm, f + 9)
    if start == 0:
        return Summary("absent") if off_start == 0 else Summary(
            "bad", "the footer's summary offsets disagree")
    if not 8 < start <= f or not (off_start == 0 or start <= off_start <= f):
        return Summary("bad", f"the footer's summary start {start} is outside the file")
    if crc and crc32(mm[start:f + 25]) != crc:
        return Summary("bad", "its CRC does not match")
    out = Summary("ok", start=start)
    pos = start
    while pos < f:
        if pos + 9 > f:
            return Summary("bad", "its records do not reach the footer")
        op = mm[pos]
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
        end = pos + 9 + length
        kind = _OPS.get(op)
        if end > f or kind not in _SUMMARY_ONLY | {"schema", "channel"} and op < 0x80:
            return Summary("bad", f"garbled record at byte {pos}")
        if kind is not None:
            used = _fields_len(mm, pos + 9, end, _LAYOUT[kind])
            if used is None:
                return Summary("bad", f"garbled {kind} record at byte {pos}")
            body = bytes(mm[pos + 9:end])
            try:
                if kind == "chunk_index":
                    o, n = struct.unpack_from("<QQ", body, 16)
                    if not (8 <= o < start and n >= 9 + 32 and o + n <= start):
                        return Summary("bad", f"chunk index at byte {pos} points outside the "
                                       "data section")
                    out.chunks[o] = n
                elif kind == "metadata_index":
                    o, n = struct.unpack_from("<QQ", body, 0)
                    if o >= 8 and o + n <= start:
                        out.metadata[o] = n
                elif kind == "schema":
                    s = Schema.read(ReadDataStream(io.BytesIO(body)))
                    out.schemas[s.id] = s
                elif kind == "channel":
                    c = Channel.read(ReadDataStream(io.BytesIO(body)))
                    out.channels[c.id] = c
                elif kind == "statistics":
                    out.statistics = Statistics.read(ReadDataStream(io.BytesIO(body)))
            except Exception as exc:  # noqa: BLE001 - unparsable = untrusted
                return Summary("bad", f"unreadable {kind} record at byte {pos} ({exc})"[:120])
        pos = end
    return out


def _index_message_count(mm, pos: int, size: int) -> int:
    """Messages listed by the Message Index records that follow a chunk ending at ``pos``."""
    n = 0
    while pos + 9 + 6 <= size and mm[pos] == 0x07:
        (length,) = struct.unpack_from("<Q", mm, pos + 1)
        used = _fields_len(mm, pos + 9, pos + 9 + length, _LAYOUT["message_index"])
        if used != length:
            break
        n += (length - 6) // 16
        pos += 9 + length
    return n


_CANDIDATE = re.compile(rb"[\x06\x0c\x0f]")


def _metadata_at(mm, o: int, n: int) -> Metadata | None:
    """The Metadata record the index says is at ``o`` (``n`` bytes), if it is one."""
    if o + n > len(mm) or mm[o] != 0x0C or _fields_len(mm, o + 9, o + n,
                                                        _LAYOUT["metadata"]) != n - 9:
        return None
    try:
        return Metadata.read(ReadDataStream(io.BytesIO(mm[o + 9:o + n])))
    except Exception:  # noqa: BLE001 - the index pointed at garbage
        return None


def read_metadata(path: str | Path, summary: Summary) -> dict[str, dict[str, str]]:
    """``{name: {key: value}}`` of the Metadata records the trusted ``summary`` indexes
    (an index entry that points at anything else is ignored)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        for o, n in sorted(summary.metadata.items()):
            md = _metadata_at(mm, o, n)
            if md is not None:
                out[md.name] = dict(md.metadata)
    return out


def summary_of(path: str | Path) -> Summary:
    """:func:`read_summary` of the file at ``path``."""
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        return read_summary(mm, len(mm))


class McapScan:
    """One scan of an MCAP file, as :func:`scan_mcap` describes; iterate it for the
    ``(channel, message)`` pairs in log-time order.

    The walk (:meth:`__iter__`) reads record framing itself; its named steps are
    :meth:`take` (queue a chunk's messages, learn its schemas and channels),
    :meth:`release` (hand out the queued messages older than a time), :meth:`damage`
    (record a problem, or raise under ``strict``), :meth:`resync` (the next offset where
    a valid record starts), :meth:`garbled` (damage, then resync) and
    :meth:`lose_chunk` (a chunk that cannot be read).
    """

    def __init__(self, path: str | Path, state: ScanState, topics: set[str] | None = None,
                 strict: bool = False) -> None:
        self.path = Path(path)
        self.state = state
        self.topics = topics
        self.strict = strict
        self.heap: list[tuple[int, int, int, Message]] = []
        self.seq = 0
        self.wanted_cids: set[int] = set()
        self.zstd = zstandard.ZstdDecompressor()
        self.mm: mmap.mmap | None = None
        self.size = 0
        self.limit = 0  # where the data section ends
        self.known: list[int] = []  # offsets where a valid record is known to start
        self.verified: dict[int, tuple[ChunkHead, bytes]] = {}  # chunks resync read
        # read-ahead of the trusted chunk index's chunks (see :meth:`prefetch`)
        self.pool: ThreadPoolExecutor | None = None
        self.ahead: dict[int, tuple[int, Future]] = {}  # offset -> (end, pending read)
        self.plan: list[tuple[int, int]] = []  # indexed chunks (offset, end), in order
        self.plan_at: dict[int, int] = {}  # offset -> its place in ``plan``
        self.zstd_ahead: zstandard.ZstdDecompressor | None = None  # the read-ahead's own

    # -- the named steps --------------------------------------------------------------
    def want(self, cid: int) -> bool:
        """Is channel ``cid`` one of the topics asked for?"""
        if self.topics is None or cid in self.wanted_cids:
            return True
        ch = self.state.channels.get(cid)
        if ch is not None and ch.topic in self.topics:
            self.wanted_cids.add(cid)
            return True
        return False

    def damage(self, kind: str, pos: int, detail: str, skipped: int = 0) -> None:
        """Record a problem at byte ``pos`` (under ``strict``: raise instead)."""
        state = self.state
        state.damage.append(Damage(kind, pos, detail, skipped))
        state.skipped_bytes += skipped
        if self.strict:
            what = "truncated" if kind == "truncated" else "corrupt data"
            raise DamagedRecordingError(
                f"{self.path}: {what} at byte {pos} ({detail}); rerun without --strict to "
                "recover the complete messages")

    def chunk_at(self, p: int, end: int) -> tuple[ChunkHead, bytes] | Exception:
        """The chunk ``mm[p:end]`` decompressed and CRC-checked, or why it is not one."""
        got = self.verified.pop(p, None)
        if got is not None:
            return got
        pending = self.ahead.pop(p, None)
        if pending is not None:
            self._submit(self.plan_at[p] + PREFETCH_DEPTH)
            if pending[0] == end:
                return pending[1].result()
        return _chunk_or_error(self.mm, p, end, self.zstd)

    def prefetch(self, chunks: dict[int, int]) -> None:
        """Decompress and CRC-check the chunks of a trusted chunk index (offset -> record
        length) ahead of the walk, ``PREFETCH_DEPTH`` at a time on one thread
        (python-zstandard releases the GIL while it decompresses, so this can overlap with
        the consumer's decoding where a core is free). The walk
        still decides every record; :meth:`chunk_at` hands it a read-ahead result only
        for exactly the bytes it asks for."""
        if len(chunks) < 2:
            return
        self.plan = sorted((o, o + n) for o, n in chunks.items())
        self.plan_at = {o: i for i, (o, _) in enumerate(self.plan)}
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="mcap-read-ahead")
        self.zstd_ahead = zstandard.ZstdDecompressor()  # used by that one thread only
        for i in range(PREFETCH_DEPTH):
            self._submit(i)

    def _submit(self, i: int) -> None:
        if self.pool is not None and i < len(self.plan):
            o, end = self.plan[i]
            self.ahead[o] = (end, self.pool.submit(_chunk_or_error, self.mm, o, end,
                                                   self.zstd_ahead))

    def stop_prefetch(self) -> None:
        """Drop the read-ahead (before the file's map closes)."""
        if self.pool is not None:
            for _end, fut in self.ahead.values():
                fut.cancel()
            self.pool.shutdown(wait=True)
            self.pool = None
        self.ahead.clear()

    def data_end_ok(self, end: int) -> bool:
        """Can the data section end at ``end``: the summary (or footer) follows?"""
        mm, size = self.mm, self.size
        return end in (self.limit, size) or (_opcode_ok(mm, end, size) and _OPS.get(mm[end])
                                             in _SUMMARY_ONLY | {"schema", "channel", "footer"})

    def resync(self, p: int) -> int:
        """The next offset after ``p`` where a valid record starts: one the summary
        indexes, a chunk whose CRC matches, or a Metadata / Data End record whose
        fields fill it exactly and that a plausible record follows."""
        mm, size, known = self.mm, self.size, self.known
        stop = known[bisect.bisect_right(known, p)] if p < known[-1] else size
        for m in _CANDIDATE.finditer(mm, p + 1, stop):
            q = m.start()
            if not _opcode_ok(mm, q, stop):
                continue
            op = mm[q]
            (n,) = struct.unpack_from("<Q", mm, q + 1)
            if op == 0x06:
                if _plausible_chunk(mm, q, stop):
                    got = self.chunk_at(q, q + 9 + n)
                    if not isinstance(got, Exception):
                        self.verified[q] = got
                        return q
                continue
            kind = _OPS[op]
            if kind == "data_end" and not self.data_end_ok(q + 9 + n):
                continue
            if (_fields_len(mm, q + 9, q + 9 + n, _LAYOUT[kind]) == n
                    and (q + 9 + n == stop or _opcode_ok(mm, q + 9 + n, size))):
                return q
        return stop

    def queue(self, m: Message) -> None:
        """Queue one message (log-time heap) if its channel is wanted."""
        if self.want(m.channel_id):
            heapq.heappush(self.heap, (m.log_time, self.seq, m.channel_id, m))
            self.seq += 1

    def take(self, records: list[Schema | Channel | Message]) -> int:
        """Queue a chunk's messages and learn its schemas and channels; returns how many
        messages it held."""
        state = self.state
        n = 0
        for r in records:
            if isinstance(r, Message):
                n += 1
                self.queue(r)
            elif isinstance(r, Schema):
                state.schemas[r.id] = r
            else:
                state.channels[r.id] = r
        return n

    def release(self, before: int | None, pos: int) -> Iterator[tuple[Channel, Message]]:
        """Hand out the queued messages older than ``before`` (all when None); one whose
        channel record was lost is reported at ``pos`` and skipped."""
        heap, state = self.heap, self.state
        while heap and (before is None or heap[0][0] < before):
            _, _, cid, m = heapq.heappop(heap)
            if cid not in state.channels:
                _unknown_channel(state, cid, pos)
                continue
            state.messages += 1
            yield state.channels[cid], m

    def lose_chunk(self, p: int, end: int, why: str) -> None:
        """A chunk that cannot be read: its index's message count is what is lost."""
        self.state.lost_chunks.append(p)
        self.state.lost_indexed_messages += _index_message_count(self.mm, end, self.limit)
        self.damage("corrupt_chunk", p, f"chunk lost: {why}"[:100])

    def garbled(self, p: int, why: str) -> tuple[int, str]:
        """Damage at ``p``, then (next valid offset, no previous record kind)."""
        nxt = self.resync(p)
        self.damage("garbled_record", p, f"{why}; skipped {nxt - p} bytes to the next valid "
                    "record", nxt - p)
        return nxt, ""

    def rec_cid(self, p: int) -> int:
        """The channel id field of the record at ``p`` (-1 past the end)."""
        return struct.unpack_from("<H", self.mm, p + 9)[0] if p + 11 <= self.size else -1

    # -- the walk -------------------------------------------------------------------
    def __iter__(self) -> Iterator[tuple[Channel, Message]]:
        path, state = self.path, self.state
        size = self.size = state.file_size = path.stat().st_size
        if size < 8:
            raise NotARecordingError(f"{path} is not an MCAP file (too short)")
        with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            self.mm = mm
            try:
                yield from self._walk(mm, size)
            finally:
                self.stop_prefetch()
                self.mm = None
        yield from self.release(None, state.file_size)

    def _walk(self, mm: mmap.mmap, size: int) -> Iterator[tuple[Channel, Message]]:
        path, state = self.path, self.state
        damage, garbled, take, lose_chunk = self.damage, self.garbled, self.take, self.lose_chunk
        chunk_at, data_end_ok, rec_cid = self.chunk_at, self.data_end_ok, self.rec_cid
        verified = self.verified
        if mm[:8] != MAGIC:
            raise NotARecordingError(f"{path} is not an MCAP file (bad magic)")
        footer = _footer_ok(mm, size)
        summ = read_summary(mm, size)
        if summ.status == "bad":
            damage("bad_summary", summ.start or size - 8 - _FOOTER_LEN,
                   f"{summ.detail}; the file was scanned linearly")
        indexed = summ.chunks if summ.trusted else {}
        if summ.trusted:
            for sch in summ.schemas.values():
                state.schemas.setdefault(sch.id, sch)
            for ch in summ.channels.values():
                state.channels.setdefault(ch.id, ch)
            self.prefetch(indexed)
        # where the data section ends: the trusted summary's start, else the footer
        limit = self.limit = (summ.start if summ.trusted else size - 8 - _FOOTER_LEN) \
            if footer else size
        known = self.known = sorted({*indexed, *(summ.metadata if summ.trusted else {}), limit})
        pos = 8
        prev = "header"
        section = "data"
        saw_footer = False
        chunked = bool(indexed)  # a file with chunks keeps every message in them

        while pos < limit:
            if pos + 9 > limit:
                if footer:
                    pos, prev = garbled(pos, "a record header cut by the summary or footer")
                    continue
                state.stopped_at = pos
                damage("truncated", pos, "file ends inside a record header: no summary "
                       "or footer")
                break
            op = mm[pos]
            (length,) = struct.unpack_from("<Q", mm, pos + 1)
            kind = _OPS.get(op)
            end = pos + 9 + length
            ientry = indexed.get(pos)
            length0, wrong = length, []
            if ientry is not None:  # the trusted chunk index says a chunk starts here
                iend, shown = pos + ientry, ientry - 9
                if op != 0x06:
                    wrong.append(f"opcode 0x{op:02x}")
                if end != iend:
                    wrong.append(f"length field {length}")
                if not _chunk_comp_ok(mm, pos, shown):
                    lose_chunk(pos, iend, "its header is garbled (compression field)")
                    pos, prev = iend, "chunk"
                    continue
                if not _plausible_chunk(mm, pos, size, shown):
                    wrong.append("records length field")
                kind, length, end = "chunk", shown, iend
            elif (op != 0x06 and end <= limit and _plausible_chunk(mm, pos, size, length)
                  and not isinstance(got0 := chunk_at(pos, end), Exception)):
                verified[pos] = got0  # a chunk whose opcode alone is garbled: its CRC says so
                wrong = [f"opcode 0x{op:02x}"]
                kind = "chunk"
            elif kind is None and op >= 0x80 and end <= limit and (
                    end == limit or _opcode_ok(mm, end, size)):
                # a private record (opcodes 0x80-0xff): no writer of robot logs uses them,
                # and a flipped high bit of a real opcode looks the same: skipped, reported
                damage("garbled_record", pos, f"record with private opcode 0x{op:02x} skipped "
                       f"whole ({length} bytes)")
                pos, prev = end, ""
                continue
            elif kind is None:
                pos, prev = garbled(pos, f"unknown opcode 0x{op:02x}")
                continue
            if end > limit:
                if not footer and end > size:
                    state.stopped_at = pos
                    if kind == "chunk":
                        n_cut = take(_cut_chunk(mm, pos, size))
                        damage("truncated", pos, f"file ends inside a chunk, {n_cut} complete "
                               "message(s) read from its start (not CRC-checked); no summary "
                               "or footer")
                    else:
                        damage("truncated", pos, "file ends inside a record: no summary or "
                               "footer")
                    break
                pos, prev = garbled(pos, f"{kind} record length {length} runs past the end of "
                                    "the data section of a file that has its footer: a "
                                    "garbled length")
                continue
            if kind == "chunk":
                chunked = True
                if ientry is None and (section != "data"
                                       or not _plausible_chunk(mm, pos, size, length)):
                    pos, prev = garbled(pos, "chunk header inconsistent with its length")
                    continue
                got = chunk_at(pos, end)
                wrong_ = f"; its {', '.join(wrong)} garbled" if wrong else ""
                if isinstance(got, Exception):
                    lose_chunk(pos, end, f"{got}{wrong_}")
                    pos, prev = end, "chunk"
                    continue
                if wrong_:
                    how = (f"(the chunk index says {length} bytes); read with the index's "
                           "length, CRC checked" if ientry is not None else
                           "; its length, header and CRC are intact: read whole")
                    damage("garbled_length" if wrong == [f"length field {length0}"]
                           else "garbled_header", pos, f"chunk {', '.join(wrong)} garbled {how}")
                head, data = got
                try:
                    inner = _chunk_records(data)
                except Exception as exc:  # noqa: BLE001 - CRC-valid but unparsable
                    lose_chunk(pos, end, str(exc))
                    pos, prev = end, "chunk"
                    continue
                times = [r.log_time for r in inner if isinstance(r, Message)]
                first = min(times) if times else head.message_start_time
                if len(data) != head.uncompressed_size or (times and (
                        head.message_start_time != first
                        or head.message_end_time != max(times))):
                    damage("garbled_header", pos, "chunk header's size or time fields "
                           "disagree with its CRC-checked content; read by its content")
                pos, prev = end, "chunk"
                # Everything older than this chunk's first message can go out.
                yield from self.release(first, pos)
                take(inner)
                continue
            # a non-chunk record: must be plausible where it stands
            problem = None
            if kind == "header" and pos != 8:
                problem = "a Header record after the file's start"
            elif kind == "footer" and not size - 8 <= end <= size:
                problem = "a Footer record before the end of the file"
            elif (k := bisect.bisect_right(known, pos)) < len(known) and known[k] < end:
                problem = (f"a {kind} record of {length} bytes runs over byte {known[k]}, "
                           "where the summary says a record starts")
            elif section == "data" and kind in _SUMMARY_ONLY:
                problem = f"a {kind} record (summary) in the data section"
            elif section == "summary" and kind in _DATA_ONLY:
                problem = f"a {kind} record (data) in the summary section"
            elif kind == "message_index" and prev not in ("chunk", "message_index"):
                problem = "a message index record that follows no chunk"
            elif kind == "message_index" and rec_cid(pos) not in state.channels:
                problem = "a message index record of an unknown channel"
            elif kind == "message" and (chunked or rec_cid(pos) not in state.channels):
                problem = ("a message record outside a chunk in a chunked file" if chunked
                           else "a message record of a channel not defined before it")
            elif kind == "data_end" and not data_end_ok(end):
                problem = "a data end record where the data section does not end"
            else:
                problem = _record_problem(mm, pos, kind, length, size)
            if problem:
                pos, prev = garbled(pos, problem)
                continue
            parsed = kind in _PARSED and not (kind == "statistics" and footer)
            body = ReadDataStream(io.BytesIO(mm[pos + 9:end])) if parsed else None
            try:
                rec: object = None
                if body is None:  # a record the scan checks but does not read
                    pass
                elif kind == "message":
                    rec = Message.read(body, length)
                elif kind == "schema":
                    rec = Schema.read(body)
                elif kind == "channel":
                    rec = Channel.read(body)
                elif kind == "metadata":
                    rec = Metadata.read(body)
                elif kind == "statistics" and not footer:
                    rec = Statistics.read(body)
            except Exception as exc:  # noqa: BLE001 - an unparsable record is corruption
                pos, prev = garbled(pos, f"unreadable {kind} record: {exc}"[:80])
                continue
            pos, prev = end, kind
            if isinstance(rec, Schema):
                state.schemas.setdefault(rec.id, rec) if section == "summary" \
                    else state.schemas.__setitem__(rec.id, rec)
            elif isinstance(rec, Channel):
                state.channels.setdefault(rec.id, rec) if section == "summary" \
                    else state.channels.__setitem__(rec.id, rec)
            elif isinstance(rec, Message):
                self.queue(rec)
            elif isinstance(rec, Metadata):
                state.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Statistics):
                state.statistics = rec
            elif kind == "data_end":
                section = "summary"
                if footer:
                    break  # the summary is read from the footer's offsets (if trusted)
            elif kind == "footer":
                saw_footer = True
                break
        if summ.trusted:
            state.statistics = summ.statistics
            if state.damage:  # metadata records a garbled neighbour may have hidden
                for o, n in summ.metadata.items():
                    md = _metadata_at(mm, o, n)
                    if md is not None:
                        state.metadata.setdefault(md.name, dict(md.metadata))
        if footer:
            state.complete = True
        elif saw_footer:
            state.stopped_at = size
            damage("truncated", size, "file ends inside its closing magic (every record "
                   "is there)")
        elif not any(d.kind == "truncated" for d in state.damage):
            state.stopped_at = pos
            damage("truncated", pos, "file ends between records: no footer")


def scan_mcap(path: str | Path, state: ScanState, topics: set[str] | None = None,
              strict: bool = False) -> Iterator[tuple[Channel, Message]]:
    """Yield ``(channel, message)`` for every complete message (of ``topics`` if given).

    ``state`` is filled as the scan goes (schemas, channels, metadata, damage). The
    record framing is walked here (opcode, length) so that every problem has an exact
    byte offset: a record running past the end of a file without its footer is a
    truncation; a record that is implausible where it stands (unknown opcode, a record
    of the other section, fields that do not fill its length, a Footer or Header in
    the middle) or a chunk that fails to decompress or to match its CRC is corruption,
    after which the scan resynchronises on the next valid record. A chunk the trusted
    summary's chunk index lists is read with the index's length whatever its own
    opcode and length fields say (its CRC still decides).
    """
    return iter(McapScan(path, state, topics, strict))
