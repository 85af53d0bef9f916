"""A chunked, indexed MCAP writer with a chosen zstd level.

Writes exactly what ``mcap.writer.Writer`` writes with its defaults (chunks with
message indexes, chunk/metadata indexes, schemas, channels and statistics repeated in
the summary, summary offsets, CRCs; the tests compare the bytes), except that the zstd
level is a parameter: mcap's writer always uses level 3, which costs ~5 ms per raw
640x480 RGB-D frame where level 1 takes ~3 ms for the same size (noisy pixels barely
compress either way). Message payloads are appended to the chunk without copies.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from dodgelab.log.mcapio import MAGIC, crc32

_MSG = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish


def _record(rec: Schema | Channel) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class McapChunkWriter:
    """Append-only MCAP writer: ``start``, ``register_*``, ``add_*``, ``finish``.

    ``zstd_level`` None = no compression; the chunk closes once it holds more than
    ``chunk_size`` bytes (as mcap's writer does).
    """

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20,
                 zstd_level: int | None = 3) -> None:
        self._out = stream
        self._chunk_size = chunk_size
        self._zstd = None if zstd_level is None else zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = Statistics(attachment_count=0, channel_count=0,
                                 channel_message_counts=defaultdict(int), chunk_count=0,
                                 message_count=0, metadata_count=0, message_start_time=0,
                                 message_end_time=0, schema_count=0)
        self._pos = 0
        self._reset_chunk()

    def _write(self, data: bytes | bytearray) -> None:
        self._out.write(data)
        self._pos += len(data)

    def _reset_chunk(self) -> None:
        self._buf = bytearray()
        self._n = 0
        self._start = 0
        self._end = 0
        self._index: dict[int, list[tuple[int, int]]] = {}

    def start(self, profile: str, library: str) -> None:
        """Magic and Header record."""
        self._write(MAGIC)
        b = RecordBuilder()
        Header(profile, library).write(b)
        self._write(b.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema (ids from 1); its record goes into the current chunk."""
        sid = len(self._schemas) + 1
        sch = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schemas[sid] = sch
        self._stats.schema_count += 1
        self._buf += _record(sch)
        self._maybe_close_chunk()
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A new channel (ids from 1); its record goes into the current chunk."""
        cid = len(self._channels) + 1
        ch = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                     schema_id=schema_id, metadata=metadata or {})
        self._channels[cid] = ch
        self._stats.channel_count += 1
        self._buf += _record(ch)
        self._maybe_close_chunk()
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes | memoryview,
                    publish_time: int, sequence: int = 0) -> None:
        """Append one message record to the current chunk."""
        st = self._stats
        st.message_start_time = log_time if st.message_count == 0 else \
            min(log_time, st.message_start_time)
        st.message_end_time = max(log_time, st.message_end_time)
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        self._start = log_time if self._n == 0 else min(self._start, log_time)
        self._end = max(self._end, log_time)
        self._index.setdefault(channel_id, []).append((log_time, len(self._buf)))
        self._n += 1
        n = len(data) if isinstance(data, bytes) else memoryview(data).nbytes
        self._buf += _MSG.pack(Opcode.MESSAGE, 22 + n, channel_id, sequence, log_time,
                               publish_time)
        self._buf += data
        self._maybe_close_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written at once (outside any chunk), and its index."""
        b = RecordBuilder()
        Metadata(name=name, metadata=data).write(b)
        rec = b.end()
        self._stats.metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(rec),
                                                    name=name))
        self._write(rec)

    def _maybe_close_chunk(self) -> None:
        if len(self._buf) > self._chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        if self._n == 0:
            return
        self._stats.chunk_count += 1
        data = self._buf
        comp = "" if self._zstd is None else "zstd"
        payload = bytes(data) if self._zstd is None else self._zstd.compress(data)
        chunk = Chunk(compression=comp, data=payload, message_start_time=self._start,
                      message_end_time=self._end, uncompressed_crc=crc32(data),
                      uncompressed_size=len(data))
        b = RecordBuilder()
        chunk.write(b)
        rec = b.end()
        start = self._pos
        self._write(rec)
        index = ChunkIndex(message_start_time=self._start, message_end_time=self._end,
                           chunk_start_offset=start, chunk_length=len(rec),
                           message_index_offsets={}, message_index_length=0,
                           compression=comp, compressed_size=len(payload),
                           uncompressed_size=len(data))
        b = RecordBuilder()
        for cid, entries in self._index.items():
            index.message_index_offsets[cid] = self._pos + b.count
            b.start_record(Opcode.MESSAGE_INDEX)
            b.write2(cid)
            b.write4(len(entries) * 16)
            for t, off in entries:
                b.write8(t)
                b.write8(off)
            b.finish_record()
        index.message_index_length = b.count
        self._write(b.end())
        self._chunk_indexes.append(index)
        self._reset_chunk()

    def finish(self) -> None:
        """Close the last chunk; write DataEnd, the summary, the footer and the magic."""
        self._close_chunk()
        b = RecordBuilder()
        DataEnd(0).write(b)
        self._write(b.end())
        start = self._pos
        s = RecordBuilder()
        offsets = []

        def group(op: Opcode, recs: list) -> None:
            g0 = s.count
            for r in recs:
                r.write(s)
            offsets.append(SummaryOffset(group_opcode=op, group_start=start + g0,
                                         group_length=s.count - g0))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [self._stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = start + s.count
        for o in offsets:
            o.write(s)
        summary = s.end()
        crc = crc32(summary)
        crc = crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, start if summary else 0,
                                offset_start), crc)
        self._write(summary)
        b = RecordBuilder()
        Footer(summary_start=start if summary else 0, summary_offset_start=offset_start,
               summary_crc=crc).write(b)
        self._write(b.end())
        self._write(MAGIC)
