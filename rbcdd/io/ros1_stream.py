"""A ROS1 bag read front to back, record by record: the way in when its index is gone.

A ROS1 bag keeps its index (the connections and where each chunk lies) at the end of the file,
so a bag cut short, a recording that crashed, or one whose end is damaged cannot be opened by
an indexed reader at all. Its records are still there in order: the bag header, then chunks
(each holding connection and message records, stored plain, bz2 or lz4), then the index. This
module walks them: :class:`Ros1Stream` lists the connections it meets and yields each message
with its connection, time and bytes, and stops with :class:`Ros1Damage` where the records stop
making sense, after everything before.

Record layout (the format's version 2.0): a 4-byte little-endian header length, the header
(fields, each a 4-byte length then ``name=value``), a 4-byte data length and the data. The
``op`` field says what a record is: 0x02 message data, 0x03 bag header, 0x04 index data, 0x05
chunk, 0x06 chunk info, 0x07 connection.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

MAGIC = b"#ROSBAG V2.0\n"
OP_MSGDATA, OP_BAGHEADER, OP_INDEX, OP_CHUNK, OP_CHUNKINFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
MAX_RECORD_BYTES = 1 << 30
"""Largest record or decompressed chunk accepted (1 GiB): beyond is damage, not data."""


class Ros1Damage(Exception):
    """The bag's records stop making sense here (cut short, or corrupt)."""


@dataclass(frozen=True)
class Ros1Connection:
    """A topic's connection as its record declares it."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    md5sum: str


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos < len(header):
        if pos + 4 > len(header):
            raise Ros1Damage("a record header is cut short")
        (n,) = struct.unpack_from("<I", header, pos)
        pos += 4
        field = header[pos : pos + n]
        if len(field) != n or b"=" not in field:
            raise Ros1Damage("a record header field is malformed")
        name, _, value = field.partition(b"=")
        out[name.decode("ascii", errors="replace")] = value
        pos += n
    return out


def _read_record(bio: BinaryIO) -> tuple[dict[str, bytes], bytes] | None:
    """The next record's header fields and data; None at a clean end of file."""
    raw = bio.read(4)
    if not raw:
        return None
    if len(raw) < 4:
        raise Ros1Damage("the file ends inside a record")
    (hlen,) = struct.unpack("<I", raw)
    if hlen > MAX_RECORD_BYTES:
        raise Ros1Damage(f"a record header claims {hlen} bytes")
    header = bio.read(hlen)
    size_raw = bio.read(4)
    if len(header) < hlen or len(size_raw) < 4:
        raise Ros1Damage("the file ends inside a record")
    (dlen,) = struct.unpack("<I", size_raw)
    if dlen > MAX_RECORD_BYTES:
        raise Ros1Damage(f"a record claims {dlen} bytes of data")
    data = bio.read(dlen)
    if len(data) < dlen:
        raise Ros1Damage("the file ends inside a record's data")
    return _fields(header), data


def _op(fields: dict[str, bytes]) -> int:
    op = fields.get("op")
    if op is None or len(op) != 1:
        raise Ros1Damage("a record has no op code")
    return op[0]


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if size > MAX_RECORD_BYTES:
        raise Ros1Damage(f"a chunk claims {size} bytes uncompressed")
    if compression == "none":
        return data
    try:
        if compression == "bz2":
            out = bz2.decompress(data)
        elif compression == "lz4":
            import lz4.frame

            out = lz4.frame.decompress(data)
        else:
            raise Ros1Damage(f"a chunk is compressed with {compression!r}")
    except (OSError, ValueError, RuntimeError) as exc:
        raise Ros1Damage(f"a chunk does not decompress: {exc}") from None
    if len(out) != size:
        raise Ros1Damage("a chunk decompresses to the wrong size")
    return out


class Ros1Stream:
    """The records of a ROS1 bag, in file order, without its index.

    Parameters
    ----------
    path : the bag.

    Raises
    ------
    Ros1Damage : not a ROS1 bag (its first line is not the format's).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        with self.path.open("rb") as bio:
            if bio.read(len(MAGIC)) != MAGIC:
                raise Ros1Damage("not a ROS1 bag (version 2.0)")
        self.connections: dict[int, Ros1Connection] = {}

    def messages(
        self, topics: set[str] | None = None
    ) -> Iterator[tuple[Ros1Connection, int, bytes]]:
        """``(connection, time ns, raw message)`` of every message (of ``topics``), in file
        order; raises :class:`Ros1Damage` where the records stop, after the messages before."""
        with self.path.open("rb") as bio:
            bio.seek(len(MAGIC))
            while True:
                record = _read_record(bio)
                if record is None:
                    return
                fields, data = record
                op = _op(fields)
                if op == OP_CHUNK:
                    compression = fields.get("compression", b"none").decode("ascii", "replace")
                    size = struct.unpack("<I", fields.get("size", b"\0\0\0\0"))[0]
                    inner = _decompress(compression, data, size)
                    yield from self._records(inner, topics)
                elif op == OP_CONNECTION:
                    self._connection(fields, data)
                elif op == OP_MSGDATA:
                    yield from self._message(fields, data, topics)

    def _records(
        self, chunk: bytes, topics: set[str] | None
    ) -> Iterator[tuple[Ros1Connection, int, bytes]]:
        import io

        bio = io.BytesIO(chunk)
        while True:
            record = _read_record(bio)
            if record is None:
                return
            fields, data = record
            op = _op(fields)
            if op == OP_CONNECTION:
                self._connection(fields, data)
            elif op == OP_MSGDATA:
                yield from self._message(fields, data, topics)

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        conn_raw = fields.get("conn")
        if conn_raw is None or len(conn_raw) != 4:
            raise Ros1Damage("a connection record has no id")
        (conn,) = struct.unpack("<I", conn_raw)
        inner = _fields(data)
        text = lambda k: inner.get(k, b"").decode("utf-8", errors="replace")  # noqa: E731
        topic = fields.get("topic", b"").decode("utf-8", errors="replace") or text("topic")
        self.connections[conn] = Ros1Connection(
            conn, topic, _normalize(text("type")), text("message_definition"), text("md5sum")
        )

    def _message(
        self, fields: dict[str, bytes], data: bytes, topics: set[str] | None
    ) -> Iterator[tuple[Ros1Connection, int, bytes]]:
        conn_raw, time_raw = fields.get("conn"), fields.get("time")
        if conn_raw is None or time_raw is None or len(conn_raw) != 4 or len(time_raw) != 8:
            raise Ros1Damage("a message record is malformed")
        (conn,) = struct.unpack("<I", conn_raw)
        sec, nsec = struct.unpack("<II", time_raw)
        c = self.connections.get(conn)
        if c is None:
            raise Ros1Damage(f"a message names connection {conn}, declared nowhere before it")
        if topics is None or c.topic in topics:
            yield c, sec * 10**9 + nsec, data


def _normalize(msgtype: str) -> str:
    """``sensor_msgs/PointCloud2`` as rosbags names it: ``sensor_msgs/msg/PointCloud2``."""
    pkg, _, name = msgtype.partition("/")
    return f"{pkg}/msg/{name}" if name and "/msg/" not in msgtype else msgtype


def typestore_for(connections: list[Ros1Connection]) -> Any:
    """A type store that knows the connections' message types from their own definitions
    (a ROS1 bag carries them), over ROS1 Noetic's."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    for c in connections:
        if c.msgtype in ts.types or not c.msgdef:
            continue
        try:
            ts.register(get_types_from_msg(c.msgdef, c.msgtype))
        except Exception:  # a definition rosbags cannot parse: that topic stays unreadable
            continue
    return ts
