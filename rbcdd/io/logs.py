"""Robot logs: many depth frames in time order, from a bag or a folder of depth images.

:func:`open_log` opens either kind behind one interface (:class:`RobotLog`): the topics it
holds (:meth:`RobotLog.topics`), the depth frames of one of them, streamed one at a time as
:class:`LogFrame` objects each carrying a :class:`~rbcdd.scan.Scan` (:meth:`RobotLog.frames`),
and the transforms recorded with them (:meth:`RobotLog.transforms`). A frame that cannot be
decoded carries its error instead, and the next one is read; damage that stops the log part-way
ends the stream with :class:`LogDamaged` after the frames before it.

- ROS bags (:mod:`rbcdd.io.bag`): ROS1 ``.bag`` files, ROS2 bags (a folder with
  ``metadata.yaml`` and a ``.db3`` or ``.mcap`` file, or the ``.mcap`` file itself), read with
  ``rosbags`` (no ROS installation); depth from ``sensor_msgs/PointCloud2``, ``Image`` with its
  ``CameraInfo``, or ``CompressedImage`` in the ``compressedDepth`` transport.
- Depth images on disk (:mod:`rbcdd.io.depth_folder`): a TUM RGB-D folder (``depth.txt``,
  ``depth/``, ``rgb/``), a folder of 16-bit PNGs, or one PNG, with the camera's intrinsics.

The heading of a frame (``heading_frame``) is the camera's yaw in a fixed frame whose axes are
the building's (``map``, say), taken from the log's transforms at the frame's stamp and
reduced to within ±45° (:func:`wall_heading_deg`): the walls lie along that frame's axes, so
the wall the camera faces is the one a multiple of 90° from its yaw.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sized
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.scan import Scan

DEFAULT_TF_TOLERANCE_MS = 50.0
"""How far a frame's stamp may lie beyond the transforms around it, milliseconds."""


class LogError(ScanError):
    """A log cannot be read as asked: not a log, no usable topic, several and none chosen."""


class LogDamaged(ScanError):
    """The log is truncated or corrupt part-way: the frames before the damage were read."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log.

    Attributes
    ----------
    name : the topic (a depth-image folder has one, named after what it holds).
    msgtype : its message type (``sensor_msgs/msg/PointCloud2`` ...).
    count : how many messages it holds.
    readable : whether rbcdd can read depth frames from it.
    why : for a depth topic rbcdd cannot read, the reason; else what it is.
    """

    name: str
    msgtype: str
    count: int
    readable: bool
    why: str = ""


@dataclass(frozen=True)
class LogFrame:
    """One depth frame of a log.

    Attributes
    ----------
    index : 0-based position of the frame in its topic.
    stamp_ns : the frame's header stamp, nanoseconds (a PNG folder without clock: the index).
    topic : the topic it came from.
    frame_id : the camera frame its points are in.
    scan : the frame as a scan (in the body frame, as every scan), or None when it failed or
        is not made yet.
    error : why it failed, else None.
    notes : what reading it did (the heading taken from the transforms, or why not).
    pending : for a frame read with ``decode=False``, what makes its scan (it raises
        :class:`~rbcdd.errors.ScanError` when the frame cannot be decoded): a picklable
        callable holding the message's data, so that a worker process can decode it
        (:meth:`decoded`); else None.
    """

    index: int
    stamp_ns: int
    topic: str
    frame_id: str
    scan: Scan | None
    error: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    pending: Callable[[], Scan] | None = None

    def decoded(self) -> LogFrame:
        """This frame with its scan made (or its error) when decoding was left ``pending``;
        else the frame itself."""
        if self.pending is None:
            return self
        try:
            scan = self.pending()
        except ScanError as exc:
            return replace(self, scan=None, error=str(exc), notes=(), pending=None)
        return replace(self, scan=scan, pending=None)


@dataclass(frozen=True)
class FrameQuery:
    """Which frames to read, and how.

    Attributes
    ----------
    topic : the depth topic; None takes the only usable one.
    every : read every n-th frame of the topic (1: all).
    start_s, end_s : seconds from the topic's first frame: frames before ``start_s`` or after
        ``end_s`` are skipped (None: no bound).
    frame : "body" or "optical" for the points, overriding the message's ``frame_id`` (a frame
        id ending in ``_optical_frame`` is optical, any other body).
    heading_frame : a fixed frame whose yaw of the camera gives each frame's heading; None
        leaves the heading to be estimated from the scan.
    tf_tolerance_ms : how far a frame's stamp may lie beyond the transforms around it.
    """

    topic: str | None = None
    every: int = 1
    start_s: float | None = None
    end_s: float | None = None
    frame: str | None = None
    heading_frame: str | None = None
    tf_tolerance_ms: float = DEFAULT_TF_TOLERANCE_MS

    def __post_init__(self) -> None:
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise LogError(f"--every must be a whole number of at least 1; got {self.every!r}")
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and (not math.isfinite(v) or v < 0):
                raise LogError(f"--{name[:-2]} must be a number of seconds >= 0; got {v!r}")
        if self.start_s is not None and self.end_s is not None and self.end_s < self.start_s:
            raise LogError("--end must not come before --start")
        if self.frame not in (None, "body", "optical"):
            raise LogError(f"frame must be 'body' or 'optical'; got {self.frame!r}")
        if not 0 <= self.tf_tolerance_ms <= 10_000:
            raise LogError("the transform tolerance must be in [0, 10000] ms")

    def wanted(self, index: int, offset_s: float) -> bool:
        """Whether the frame at ``index``, ``offset_s`` after the topic's first, is read."""
        if index % self.every:
            return False
        if self.start_s is not None and offset_s < self.start_s:
            return False
        return not (self.end_s is not None and offset_s > self.end_s)


class RobotLog(Protocol):
    """What every kind of log offers (:func:`open_log`)."""

    path: Path

    def topics(self) -> list[TopicInfo]:
        """Every topic, with its type, count and whether rbcdd can read it."""
        ...

    def depth_topic(self, topic: str | None) -> str:
        """``topic`` checked, or the only usable depth topic.

        Raises
        ------
        LogError : the topic is not there or not readable; none is usable; several are and
            none was chosen (the message lists them).
        """
        ...

    def frames(self, query: FrameQuery, decode: bool = True) -> Iterator[LogFrame]:
        """The topic's frames in order, as the query selects them.

        With ``decode=False`` each frame's points are left to :meth:`LogFrame.decoded` (the
        message is read and its stamp, frame and heading found here).

        Raises
        ------
        LogDamaged : after the frames before the damage, when the log is cut or corrupt.
        """
        ...

    def frame_count(self, topic: str) -> int:
        """How many frames the topic holds."""
        ...

    def transforms(self) -> TransformSource:
        """The log's transforms (empty for a folder of depth images)."""
        ...

    def index(self, topic: str, progress: Any = None) -> Sized:
        """Make every frame of ``topic`` reachable by :meth:`frame` (one pass over the log);
        its length is the number of frames reached."""
        ...

    def frame(self, topic: str, i: int, query: FrameQuery | None = None) -> LogFrame:
        """The ``i``-th frame of ``topic`` on its own (after :meth:`index`).

        Raises
        ------
        IndexError : there is no such frame.
        """
        ...

    def close(self) -> None:
        """Release what :meth:`frame` keeps open."""
        ...


class TransformSource(Protocol):
    def lookup(
        self, target: str, source: str, stamp_ns: int, tolerance_ns: int = ...
    ) -> np.ndarray: ...

    def frames(self) -> set[str]: ...


def choose_topic(topics: list[TopicInfo], topic: str | None, where: str) -> str:
    """The depth topic to read: ``topic`` when readable, else the only readable one.

    Raises
    ------
    LogError : as :meth:`RobotLog.depth_topic` says.
    """
    usable = [t for t in topics if t.readable]
    if topic is not None:
        found = next((t for t in topics if t.name == topic), None)
        if found is None:
            names = ", ".join(t.name for t in usable) or "none"
            raise LogError(f"{where} has no topic {topic!r}; depth topics: {names}")
        if not found.readable:
            raise LogError(f"{topic} ({found.msgtype}): {found.why}")
        return topic
    if not usable:
        refused = [f"{t.name} ({t.why})" for t in topics if t.why and not t.readable]
        extra = f"; refused: {'; '.join(refused)}" if refused else ""
        raise LogError(f"{where} holds no depth topic rbcdd can read{extra}")
    if len(usable) > 1:
        listed = ", ".join(f"{t.name} ({t.msgtype.rsplit('/', 1)[-1]}, {t.count})" for t in usable)
        raise LogError(f"{where} holds several depth topics; choose one with --topic: {listed}")
    return usable[0].name


def wall_heading_deg(yaw_deg: float) -> float:
    """A camera's yaw in a frame whose axes are the building's, as the heading of the wall it
    faces: reduced by a multiple of 90° to within [-45, 45)."""
    return (yaw_deg + 45.0) % 90.0 - 45.0


def is_optical(frame_id: str) -> bool:
    """Whether a ROS frame id names a camera optical frame (``*_optical_frame``, as REP-103
    and every camera driver name them)."""
    return frame_id.rstrip("/").endswith("optical_frame")


def is_log(path: Path) -> bool:
    """Whether ``path`` is a robot log rather than a scan file or a folder of scans."""
    from rbcdd.io.bag import is_bag
    from rbcdd.io.depth_folder import is_depth_folder

    return is_bag(path) or is_depth_folder(path)


def open_log(
    path: str | Path,
    *,
    intrinsics: str | None = None,
    camera_info: str | Path | None = None,
    depth_scale: float | None = None,
) -> RobotLog:
    """Open a bag or a folder of depth images.

    Parameters
    ----------
    path : a ``.bag``, a ROS2 bag folder, an ``.mcap`` file, a TUM RGB-D folder, a folder of
        16-bit PNGs or one PNG.
    intrinsics, camera_info, depth_scale : for depth images on disk: ``"fx,fy,cx,cy"``, or a
        ROS camera calibration YAML, and the depth units per metre (1000, millimetres, by
        default; 5000 for TUM RGB-D, taken by default for a TUM folder).

    Raises
    ------
    LogError : not a log, or a depth folder without intrinsics.
    """
    from rbcdd.io.bag import BagLog, is_bag
    from rbcdd.io.depth_folder import DepthFolderLog, is_depth_folder

    p = Path(path)
    if is_bag(p):
        if intrinsics or camera_info or depth_scale:
            raise LogError(
                f"{p.name}: --intrinsics, --camera-info and --depth-scale are for depth images "
                "on disk; a bag carries its CameraInfo"
            )
        return BagLog(p)
    if is_depth_folder(p):
        return DepthFolderLog(p, intrinsics=intrinsics, camera_info=camera_info, scale=depth_scale)
    raise LogError(f"{p}: not a robot log (a bag, or a folder of depth images)")
