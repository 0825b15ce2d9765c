"""ROS bags as robot logs (:class:`BagLog`), read with ``rosbags``: no ROS installation needed.

ROS1 ``.bag`` files, ROS2 bags (a folder with ``metadata.yaml`` holding ``.db3`` or ``.mcap``
files) and bare ``.mcap`` files are read through ``rosbags.highlevel.AnyReader`` with the
ROS2 Humble type store as the default (older ROS2 bags carry no type definitions of their
own). Messages are streamed one at a time, never the bag whole: a bag of any size is read in
the memory of a few frames.

Depth comes from three message types (:mod:`rbcdd.io.ros_messages` decodes them):

- ``sensor_msgs/PointCloud2``: organized clouds, with packed colours;
- ``sensor_msgs/Image`` (``16UC1`` millimetres, ``32FC1`` metres), back-projected with the
  ``sensor_msgs/CameraInfo`` of the same namespace (``/camera/depth/image_raw`` pairs with
  ``/camera/depth/camera_info``), the one of the same stamp when there is one, else the last;
- ``sensor_msgs/CompressedImage`` in the ``compressedDepth`` transport (PNG), paired likewise;
  a lossy ``compressed`` topic is not depth and is refused with the reason.

Transforms come from ``/tf`` and ``/tf_static`` (and ``nav_msgs/Odometry`` topics, as the
odometry's own transform), read in a first pass over those topics alone.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rbcdd.errors import RbcddError, ScanError
from rbcdd.io.bag_readers import BagReader
from rbcdd.io.logs import (
    FrameQuery,
    LogDamaged,
    LogError,
    LogFrame,
    TopicInfo,
    choose_topic,
    is_optical,
    wall_heading_deg,
)
from rbcdd.scan import Scan

POINTS = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
DEPTH_TYPES = (POINTS, IMAGE, COMPRESSED)
DEPTH_ENCODINGS = ("16UC1", "32FC1", "mono16")
BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def is_bag(path: Path) -> bool:
    """A ROS1 ``.bag``, an ``.mcap`` or ``.db3`` file, or a folder holding ``metadata.yaml``."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in BAG_SUFFIXES


def _reader_path(path: Path) -> Path:
    """What ``AnyReader`` opens: a ``.db3`` file is read through its bag folder."""
    if path.suffix.lower() == ".db3" and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


def _namespace(topic: str) -> str:
    """``/camera/depth`` of ``/camera/depth/image_raw`` and of
    ``/camera/depth/image_raw/compressedDepth``."""
    parts = topic.rstrip("/").split("/")
    if parts and parts[-1] in ("compressedDepth", "compressed"):
        parts = parts[:-1]
    return "/".join(parts[:-1])


def _damage(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:200]


class BagLog:
    """A ROS bag, as :class:`rbcdd.io.logs.RobotLog` describes it.

    Parameters
    ----------
    path : the bag (a ``.bag`` or ``.mcap`` file, or a ROS2 bag folder).

    Raises
    ------
    LogError : it cannot be opened as a bag (the message says why).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._tf: Any = None
        self._indexes: dict[str, FrameIndex] = {}
        self._reader: BagReader | None = None
        self._lock = threading.Lock()
        self.index_damage: str | None = None
        """Why the index pass stopped early (a damaged bag), else None."""
        self.tf_damage: str | None = None
        """Why the transforms' pass stopped early (a damaged bag), else None."""
        self._topics: list[TopicInfo] | None = None
        with self._open() as reader:
            self.indexed = reader.indexed
            self.damage: str | None = getattr(reader, "damage", None)
            """For a bag read front to back, where its records break off; else None."""

    def _open(self) -> _Opened:
        from rbcdd.io.bag_readers import open_reader

        if not self.path.exists():
            raise LogError("no such file or folder")
        try:
            reader = open_reader(_reader_path(self.path))
        except Exception as exc:  # rosbags raises its own errors, and OSError, for bad files
            raise LogError(f"not a readable bag: {_damage(exc)}") from None
        return _Opened(reader)

    # ------------------------------------------------------------------------------ topics

    def topics(self) -> list[TopicInfo]:
        """Every topic of the bag, whether rbcdd can read depth from it, and why not."""
        if self._topics is None:
            with self._open() as reader:
                listed = reader.topics()
                self._topics = [self._describe(reader, listed, name) for name in sorted(listed)]
        return self._topics

    def _describe(
        self, reader: BagReader, listed: dict[str, tuple[str, int]], name: str
    ) -> TopicInfo:
        msgtype, count = listed[name]
        if msgtype not in DEPTH_TYPES:
            return TopicInfo(name, msgtype, count, False, "")
        if msgtype == POINTS:
            return TopicInfo(name, msgtype, count, True, "organized depth points")
        first = self._first(reader, name, msgtype)
        if first is None:
            return TopicInfo(name, msgtype, count, False, "holds no message")
        if msgtype == COMPRESSED and "compresseddepth" not in str(first.format).lower():
            return TopicInfo(
                name, msgtype, count, False,
                f"a lossy '{first.format}' image, not depth: record the compressedDepth "
                "transport (image_raw/compressedDepth) instead",
            )  # fmt: skip
        if msgtype == IMAGE and str(first.encoding) not in DEPTH_ENCODINGS:
            return TopicInfo(
                name, msgtype, count, False,
                f"encoding {first.encoding} is not depth ({', '.join(DEPTH_ENCODINGS)})",
            )  # fmt: skip
        if _camera_info_topic(listed, name) is None:
            return TopicInfo(
                name, msgtype, count, False,
                f"no sensor_msgs/CameraInfo in {_namespace(name) or '/'}: its depth cannot be "
                "back-projected",
            )  # fmt: skip
        return TopicInfo(name, msgtype, count, True, "depth image with its CameraInfo")

    @staticmethod
    def _first(reader: BagReader, topic: str, msgtype: str) -> Any:
        for _, _, _, raw in reader.messages({topic}):
            return reader.deserialize(raw, msgtype)
        return None

    def _info_topic(self, topic: str) -> str | None:
        listed = {t.name: (t.msgtype, t.count) for t in self.topics()}
        return None if listed[topic][0] == POINTS else _camera_info_topic(listed, topic)

    def depth_topic(self, topic: str | None) -> str:
        return choose_topic(self.topics(), topic, self.path.name)

    def frame_count(self, topic: str) -> int:
        return next((t.count for t in self.topics() if t.name == topic), 0)

    def _msgtype(self, topic: str) -> str:
        return next(t.msgtype for t in self.topics() if t.name == topic)

    # ------------------------------------------------------------------------------ transforms

    def transforms(self) -> Any:
        """Every transform of ``/tf``, ``/tf_static`` and the odometry topics, in a buffer
        (read once, in a pass over those topics alone)."""
        if self._tf is None:
            from rbcdd.io.ros_transforms import odometry_transform, tf_transforms
            from rbcdd.io.tf import TransformBuffer

            buffer = TransformBuffer()
            wanted = {t.name for t in self.topics() if t.msgtype in (TF, ODOMETRY)}
            with self._open() as reader:
                try:
                    for topic, msgtype, _, raw in reader.messages(wanted):
                        msg = reader.deserialize(raw, msgtype)
                        if msgtype == ODOMETRY:
                            buffer.add(odometry_transform(msg))
                            continue
                        static = topic.rstrip("/").endswith("tf_static")
                        for t in tf_transforms(msg):
                            buffer.add(t, static=static)
                except RbcddError:
                    raise
                except Exception as exc:  # the bag ends or breaks part-way: keep what was read
                    self.tf_damage = _damage(exc)
            self._tf = buffer
        return self._tf

    # ------------------------------------------------------------------------------ frames

    def frames(self, query: FrameQuery, decode: bool = True) -> Iterator[LogFrame]:
        """The depth frames of ``query.topic`` (or the only depth topic), in order; with
        ``decode=False`` their points are left to :meth:`LogFrame.decoded`."""
        topic = self.depth_topic(query.topic)
        msgtype = self._msgtype(topic)
        tf = self.transforms() if query.heading_frame else None
        info_topic = self._info_topic(topic)
        decoder = _FrameDecoder(self.path, topic, msgtype, query, tf)
        index = 0
        with self._open() as reader:
            messages = reader.messages({topic} | ({info_topic} if info_topic else set()))
            while True:
                try:
                    name, mtype, _, raw = next(messages)
                except StopIteration:
                    return
                except Exception as exc:
                    raise LogDamaged(
                        f"the bag is damaged after {index} frames of {topic}: {_damage(exc)}"
                    ) from None
                try:
                    msg = reader.deserialize(raw, mtype)
                except Exception as exc:
                    if name == topic:
                        yield LogFrame(index, 0, topic, "", None, f"cannot decode: {_damage(exc)}")
                        index += 1
                    continue
                if name == info_topic:
                    decoder.camera_info(msg)
                    continue
                frame = decoder.frame(msg, index, decode)
                index += 1
                if frame is not None:
                    yield frame

    def index(self, topic: str, progress: Any = None) -> FrameIndex:
        """Index ``topic`` for :meth:`frame`: one pass over its messages' bag times (their data
        is not decoded), and its CameraInfo's; kept for later calls.

        ``progress(done, total)`` is called as messages are passed.
        """
        from rbcdd.io.ros_messages import camera_info_intrinsics, stamp_ns

        found = self._indexes.get(topic)
        if found is not None:
            return found
        index = FrameIndex()
        total = self.frame_count(topic)
        info_topic = self._info_topic(topic)
        last = None
        with self._open() as reader:
            try:
                for name, mtype, when, raw in reader.messages({topic, info_topic or topic}):
                    if name == info_topic:
                        try:
                            msg = reader.deserialize(raw, mtype)
                            intr = camera_info_intrinsics(msg)
                        except Exception:  # a bad CameraInfo pairs with nothing
                            continue
                        index.intrinsics.append((when, stamp_ns(msg.header), intr))
                        continue
                    index.repeats.append(index.repeats[-1] + 1 if when == last else 0)
                    index.times.append(when)
                    last = when
                    if progress is not None and len(index.times) % 50 == 0:
                        progress(len(index.times), total)
            except Exception as exc:  # damaged part-way: the frames before it stay reachable
                self.index_damage = f"damaged after {len(index.times)} frames: {_damage(exc)}"
        self._indexes[topic] = index
        return index

    def frame(self, topic: str, i: int, query: FrameQuery | None = None) -> LogFrame:
        """The ``i``-th frame of ``topic`` (0-based), read on its own (:meth:`index` first).

        Raises
        ------
        IndexError : ``i`` is beyond the indexed frames.
        """
        import bisect

        query = query or FrameQuery(topic=topic)
        index = self.index(topic)
        if not 0 <= i < len(index):
            raise IndexError(f"{topic} has {len(index)} frames; no frame {i}")
        msgtype = self._msgtype(topic)
        tf = self.transforms() if query.heading_frame else None
        decoder = _FrameDecoder(self.path, topic, msgtype, query, tf)
        when = index.times[i]
        msg = None
        with self._lock:
            reader = self._random_reader()
            # an indexed reader finds the message by its time; a stream reads up to it
            window = (when, when + 1) if reader.indexed else (None, None)
            skip = index.repeats[i] if reader.indexed else i
            for _, mtype, _, raw in reader.messages({topic}, *window):
                if skip == 0:
                    msg = reader.deserialize(raw, mtype)
                    break
                skip -= 1
        if msg is None:
            raise IndexError(f"frame {i} of {topic} is no longer where the index found it")
        if index.intrinsics:
            from rbcdd.io.ros_messages import stamp_ns

            stamp = stamp_ns(msg.header)
            same = [x for x in index.intrinsics if x[1] == stamp]
            k = bisect.bisect_right([x[0] for x in index.intrinsics], when) - 1
            decoder.latest = same[0][2] if same else index.intrinsics[max(k, 0)][2]
        return decoder.decode(msg, i)

    def _random_reader(self) -> BagReader:
        """One reader kept open for :meth:`frame` (callers hold ``_lock``)."""
        if self._reader is None:
            self._reader = self._open().reader
        return self._reader

    def close(self) -> None:
        """Close the reader :meth:`frame` keeps open."""
        with self._lock:
            if self._reader is not None:
                self._reader.close()
                self._reader = None


def _camera_info_topic(listed: dict[str, tuple[str, int]], topic: str) -> str | None:
    ns = _namespace(topic)
    infos = sorted(n for n, (mtype, _) in listed.items() if mtype == CAMERA_INFO)
    return next((n for n in infos if _namespace(n) == ns), None)


class FrameIndex:
    """Where each message of a depth topic lies in the bag: its bag time, and how many earlier
    messages of the topic share it (random access by :meth:`BagLog.frame`), with the camera's
    intrinsics as its CameraInfo messages gave them."""

    def __init__(self) -> None:
        self.times: list[int] = []
        self.repeats: list[int] = []
        self.intrinsics: list[tuple[int, int, Any]] = []  # (bag time, header stamp, intrinsics)

    def __len__(self) -> int:
        return len(self.times)


class _Opened:
    """``AnyReader`` as a context manager that closes it whatever happens."""

    def __init__(self, reader: Any) -> None:
        self.reader = reader

    def __enter__(self) -> Any:
        return self.reader

    def __exit__(self, *exc: object) -> None:
        self.reader.close()


class _FrameDecoder:
    """Turns one depth message into a :class:`LogFrame` (the camera's intrinsics kept from its
    CameraInfo messages)."""

    def __init__(self, path: Path, topic: str, msgtype: str, query: FrameQuery, tf: Any) -> None:
        self.path, self.topic, self.msgtype, self.query, self.tf = path, topic, msgtype, query, tf
        self.intrinsics: dict[int, Any] = {}
        self.latest: Any = None
        self.first_ns: int | None = None

    def camera_info(self, msg: Any) -> None:
        from rbcdd.io.ros_messages import camera_info_intrinsics, stamp_ns

        try:
            intr = camera_info_intrinsics(msg)
        except ScanError:
            return
        self.latest = intr
        self.intrinsics[stamp_ns(msg.header)] = intr
        if len(self.intrinsics) > 64:  # only the last few are ever paired
            self.intrinsics.pop(next(iter(self.intrinsics)))

    def frame(self, msg: Any, index: int, decode: bool = True) -> LogFrame | None:
        """The frame of ``msg`` when the query wants it, else None."""
        from rbcdd.io.ros_messages import stamp_ns

        stamp = stamp_ns(msg.header)
        if self.first_ns is None:
            self.first_ns = stamp
        if not self.query.wanted(index, (stamp - self.first_ns) * 1e-9):
            return None
        return self.decode(msg, index, decode)

    def decode(self, msg: Any, index: int, decode: bool = True) -> LogFrame:
        """``msg`` as the frame at ``index``, or the error that stops it; with ``decode=False``
        its points are left pending (:meth:`LogFrame.decoded`)."""
        from rbcdd.io.ros_messages import stamp_ns

        stamp = stamp_ns(msg.header)
        frame_id = str(msg.header.frame_id).lstrip("/")
        try:
            intr = None
            if self.msgtype == POINTS:
                frame = self.query.frame or ("optical" if is_optical(frame_id) else "body")
            else:
                intr = self.intrinsics.get(stamp, self.latest)
                if intr is None:
                    raise ScanError(
                        "no CameraInfo arrived before this frame: cannot back-project it"
                    )
                frame = self.query.frame or "optical"
            heading, notes = self._heading(stamp, frame_id, frame)
            sidecar = {
                "frame_index": index,
                "stamp_ns": stamp,
                "topic": self.topic,
                "frame_id": frame_id,
            }
            make = MessageScan(
                self.msgtype,
                msg if decode else plain_message(msg),
                intr,
                frame,
                heading,
                sidecar,
                str(self.path),
            )
            if not decode:
                return LogFrame(index, stamp, self.topic, frame_id, None, None, notes, make)
            scan = make()
        except ScanError as exc:
            return LogFrame(index, stamp, self.topic, frame_id, None, str(exc))
        return LogFrame(index, stamp, self.topic, frame_id, scan, None, notes)

    def _heading(
        self, stamp: int, frame_id: str, frame: str
    ) -> tuple[float | None, tuple[str, ...]]:
        """The heading of the camera in ``query.heading_frame`` at ``stamp``, or None with a
        note saying why not."""
        if self.query.heading_frame is None or self.tf is None:
            return None, ()
        from rbcdd.io.tf import body_pose, yaw_deg

        tol = int(self.query.tf_tolerance_ms * 1e6)
        try:
            T = self.tf.lookup(self.query.heading_frame, frame_id, stamp, tol)
        except LookupError as exc:
            return None, (f"no heading from the transforms ({exc}); estimated from the scan",)
        if frame == "optical":
            T = body_pose(T)
        yaw = yaw_deg(T[:3, :3])
        heading = wall_heading_deg(yaw)
        if not math.isfinite(heading):
            return None, ("the transforms give no finite yaw; estimated from the scan",)
        note = (
            f"heading {heading:.1f}° from the camera's yaw {yaw:.1f}° in {self.query.heading_frame}"
        )
        return heading, (note,)


def plain_message(msg: Any) -> Any:
    """A deserialized message as nested :class:`types.SimpleNamespace` objects with the same
    fields (its arrays kept): the message classes ``rosbags`` makes at run time do not
    unpickle in another process, these do."""
    from types import SimpleNamespace

    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        return SimpleNamespace(
            **{f.name: plain_message(getattr(msg, f.name)) for f in dataclasses.fields(msg)}
        )
    if isinstance(msg, list):
        return [plain_message(m) for m in msg]
    return msg


@dataclasses.dataclass(frozen=True)
class MessageScan:
    """Makes the :class:`~rbcdd.scan.Scan` of one depth message; picklable, so that a worker
    process can do it (:attr:`LogFrame.pending`).

    Attributes
    ----------
    msgtype : the message's type (one of :data:`DEPTH_TYPES`).
    msg : the message (or its :func:`plain_message`).
    intrinsics : the camera's, for a depth image; None for a point cloud.
    frame : "body" or "optical", the frame of its points.
    heading_deg : the heading found in the transforms, or None.
    sidecar, path : what the scan records of where it came from.
    """

    msgtype: str
    msg: Any
    intrinsics: Any
    frame: str
    heading_deg: float | None
    sidecar: dict[str, Any]
    path: str

    def __call__(self) -> Scan:
        """The scan, in the body frame.

        Raises
        ------
        ScanError : the message cannot be decoded, or its points are not a scan.
        """
        from rbcdd.io.arrays import make_scan
        from rbcdd.io.depth import backproject
        from rbcdd.io.ros_messages import compressed_depth, image_depth, pointcloud2_points

        rgb = None
        if self.msgtype == POINTS:
            points, rgb = pointcloud2_points(self.msg)
        else:
            intr = self.intrinsics
            depth = image_depth(self.msg) if self.msgtype == IMAGE else compressed_depth(self.msg)
            if depth.shape != (intr.height, intr.width):
                raise ScanError(
                    f"the depth image is {depth.shape[1]}x{depth.shape[0]}, its CameraInfo "
                    f"{intr.width}x{intr.height}"
                )
            points = backproject(depth, intr)
        return make_scan(
            points,
            frame=self.frame,
            rgb=rgb,
            heading_deg=self.heading_deg,
            heading_source="tf" if self.heading_deg is not None else None,
            sidecar=self.sidecar,
            path=self.path,
            copy=False,  # the decoders' arrays are fresh
        )
