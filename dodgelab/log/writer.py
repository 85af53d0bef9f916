"""Write ROS 2 MCAP bags the way a real rig does: CDR messages, ``ros2msg`` schemas, zstd chunks."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dodgelab.log.mcapwrite import McapChunkWriter
from dodgelab.log.typestore import base_typestore, msgdef

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

LIBRARY = "dodgelab"


class McapBagWriter:
    """A small ROS 2 MCAP writer over ``mcap.writer.Writer``.

    Messages are rosbags message objects, serialised to CDR with the store ``ts``.
    The file is written to ``path + '.part'`` and renamed on :meth:`close`, so a crash
    never leaves a half-written bag under the final name. Output is deterministic:
    the same calls give the same bytes. ``compression`` is ``zstd`` (at ``zstd_level``;
    3 is what ``mcap``'s own writer uses) or ``none``. ``msgdefs`` (msgtype -> its
    ``ros2msg`` schema text) gives schemas known in advance: a writer that registers only
    those and writes only raw CDR (:meth:`write_raw`) never builds a type store.

    Example::

        with McapBagWriter("out.mcap") as w:
            w.write("/vrpn_mocap/uav/pose", "geometry_msgs/msg/PoseStamped", msg, t_ns)
    """

    def __init__(self, path: str | Path, ts: Typestore | None = None,
                 chunk_size: int = 1 << 20, compression: str = "zstd",
                 zstd_level: int = 3, msgdefs: Mapping[str, str] | None = None) -> None:
        if compression not in ("zstd", "none"):
            raise ValueError(f"compression {compression!r}: use 'zstd' or 'none'")
        self.path = Path(path)
        self._ts = ts
        self._msgdefs = dict(msgdefs or {})
        self._tmp = self.path.with_name(self.path.name + ".part")
        self._f = open(self._tmp, "wb")  # noqa: SIM115 - closed in close()
        self._w = McapChunkWriter(self._f, chunk_size=chunk_size,
                                  zstd_level=zstd_level if compression == "zstd" else None)
        self._w.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._closed = False

    @property
    def ts(self) -> Typestore:
        """The type store messages are serialised with (the stock one unless given;
        built at first use)."""
        if self._ts is None:
            self._ts = base_typestore()
        return self._ts

    def channel(self, topic: str, msgtype: str) -> int:
        """Register (once) and return the channel id of ``topic`` carrying ``msgtype``."""
        cid = self._channels.get(topic)
        if cid is not None:
            if self._types[topic] != msgtype:
                raise ValueError(f"topic {topic} already carries {self._types[topic]}")
            return cid
        sid = self._schemas.get(msgtype)
        if sid is None:
            text = self._msgdefs.get(msgtype)
            if text is None:
                text = msgdef(self.ts, msgtype)
            sid = self._w.register_schema(msgtype, "ros2msg", text.encode())
            self._schemas[msgtype] = sid
        cid = self._w.register_channel(topic, "cdr", sid, metadata={})
        self._channels[topic] = cid
        self._types[topic] = msgtype
        return cid

    def write(self, topic: str, msgtype: str, msg: Any, log_time_ns: int) -> None:
        """Serialise ``msg`` to CDR and append it with ``log_time = publish_time = log_time_ns``."""
        cid = self.channel(topic, msgtype)
        data = self.ts.serialize_cdr(msg, msgtype)
        self._w.add_message(cid, log_time=int(log_time_ns), data=data,
                            publish_time=int(log_time_ns))

    def write_raw(self, topic: str, msgtype: str, data: bytes, log_time_ns: int) -> None:
        """Append already-serialised CDR ``data``."""
        cid = self.channel(topic, msgtype)
        self._w.add_message(cid, log_time=int(log_time_ns), data=data,
                            publish_time=int(log_time_ns))

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """Add an MCAP metadata record (string -> string)."""
        self._w.add_metadata(name, {k: str(v) for k, v in values.items()})

    def metadata_json(self, name: str, obj: Any) -> None:
        """Add ``obj`` as canonical JSON under key ``json`` of metadata record ``name``."""
        self.metadata(name, {"json": json.dumps(obj, sort_keys=True, separators=(",", ":"))})

    def close(self) -> None:
        """Finish the file (summary + footer) and move it to its final name."""
        if self._closed:
            return
        self._closed = True
        self._w.finish()
        self._f.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the partial file."""
        if not self._closed:
            self._closed = True
            self._f.close()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> McapBagWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
