"""Two ways into a bag, behind one interface: through its index (``rosbags``' ``AnyReader``,
every format), or front to back (:mod:`rbcdd.io.ros1_stream`, a ROS1 bag whose index is
damaged or missing, as a recording cut short leaves it).

:func:`open_reader` tries the index first and falls back to the stream for a ROS1 bag; either
reader lists its topics (:meth:`BagReader.topics`), yields messages in time order (file order
for the stream) with :meth:`BagReader.messages`, and deserializes them.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

from rbcdd.io.ros1_stream import Ros1Damage, Ros1Stream, typestore_for


class BagReader(Protocol):
    """An open bag."""

    indexed: bool
    """Whether the bag's index was read (messages can be found by time)."""

    def topics(self) -> dict[str, tuple[str, int]]:
        """Topic -> (message type, message count)."""
        ...

    def messages(
        self, topics: set[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, msgtype, bag time ns, raw)`` of ``topics``' messages, bag times in
        ``[start, stop)`` when given (an indexed reader only)."""
        ...

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """A raw message as a Python object."""
        ...

    def close(self) -> None: ...


class IndexedReader:
    """A bag read through its index by ``rosbags.highlevel.AnyReader`` (ROS1, ROS2 sqlite3 and
    MCAP), with the ROS2 Humble type store for bags that carry no type definitions."""

    indexed = True

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        self._reader.open()

    def topics(self) -> dict[str, tuple[str, int]]:
        return {n: (str(i.msgtype), int(i.msgcount)) for n, i in self._reader.topics.items()}

    def messages(
        self, topics: set[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        conns = [c for c in self._reader.connections if c.topic in topics]
        for conn, when, raw in self._reader.messages(connections=conns, start=start, stop=stop):
            yield conn.topic, conn.msgtype, int(when), raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)

    def close(self) -> None:
        self._reader.close()


class StreamReader:
    """A ROS1 bag read front to back, its index not used (:class:`Ros1Stream`). Its topics are
    those met in a first pass, counted up to where the bag breaks off (``damage`` says why)."""

    indexed = False

    def __init__(self, path: Path) -> None:
        self._stream = Ros1Stream(path)
        counts: dict[str, int] = {}
        self.damage: str | None = None
        try:
            for conn, _, _ in self._stream.messages():
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
        except Ros1Damage as exc:
            self.damage = str(exc)
        conns = list(self._stream.connections.values())
        self._topics = {c.topic: (c.msgtype, counts.get(c.topic, 0)) for c in conns}
        self._ts = typestore_for(conns)

    def topics(self) -> dict[str, tuple[str, int]]:
        return dict(self._topics)

    def messages(
        self, topics: set[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        for conn, when, raw in self._stream.messages(topics):
            if (start is None or when >= start) and (stop is None or when < stop):
                yield conn.topic, conn.msgtype, when, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._ts.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        """Nothing is kept open between passes."""


def open_reader(path: Path) -> BagReader:
    """An open reader of the bag at ``path`` (its index; for a ROS1 bag that has none left,
    front to back).

    Raises
    ------
    OSError, Exception : what the readers raise for a file that is not a bag at all (the
        caller turns it into one message).
    """
    try:
        return IndexedReader(path)
    except Exception:
        if path.is_file() and path.suffix.lower() == ".bag":
            try:
                return StreamReader(path)
            except Ros1Damage:
                pass
        raise
