"""Depth images on disk as robot logs (:class:`DepthFolderLog`).

Three layouts are read:

- a **TUM RGB-D** folder (``depth.txt`` and ``rgb.txt`` listing ``timestamp filename``, with
  ``depth/`` and ``rgb/``): depth in units of 1/5000 m by default, and each depth image paired
  with the colour image nearest in time;
- a **folder of 16-bit PNGs**, sorted by name, millimetres by default;
- **one 16-bit PNG**.

Without a clock the frames' stamps are their indices. The camera is given by ``--intrinsics
fx,fy,cx,cy`` or a ROS camera-calibration YAML (``--camera-info``); a TUM folder without either
takes the dataset's documented defaults (525, 525, 319.5, 239.5). The points are
back-projected in the camera's optical frame.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rbcdd.errors import ScanError
from rbcdd.io.logs import FrameQuery, LogError, LogFrame, TopicInfo, choose_topic
from rbcdd.scan import Scan

PNG_TOPIC = "depth"
"""The name a depth folder's one topic goes by."""

DEPTH_MSGTYPE = "16-bit PNG depth images"

OPTICAL_FRAME_ID = "camera_optical_frame"
"""The frame id of a depth image's points (back-projected in the camera's optical frame)."""


def is_depth_folder(path: Path) -> bool:
    """A TUM RGB-D folder, a folder whose files are PNGs, or a ``.png`` file."""
    if path.is_file():
        return path.suffix.lower() == ".png"
    if not path.is_dir():
        return False
    if (path / "depth.txt").is_file():
        return True
    files = [q for q in path.iterdir() if q.is_file() and not q.name.startswith(".")]
    return (
        bool(files)
        and all(q.suffix.lower() in (".png", ".yaml", ".yml", ".txt") for q in files)
        and any(q.suffix.lower() == ".png" for q in files)
    )


class _NoTransforms:
    """A depth folder records no transforms."""

    def lookup(self, target: str, source: str, stamp_ns: int, tolerance_ns: int = 0) -> Any:
        raise LookupError("a folder of depth images records no transforms")

    def frames(self) -> set[str]:
        return set()


class DepthFolderLog:
    """Depth images on disk, as :class:`rbcdd.io.logs.RobotLog` describes it.

    Parameters
    ----------
    path : the folder (TUM or PNGs) or one PNG.
    intrinsics : ``"fx,fy,cx,cy"``.
    camera_info : a ROS camera-calibration YAML (instead of ``intrinsics``).
    scale : depth units per metre; None: 5000 for TUM, 1000 otherwise.

    Raises
    ------
    LogError : no intrinsics where they are needed, both kinds given, or nothing to read.
    """

    def __init__(
        self,
        path: Path,
        *,
        intrinsics: str | None = None,
        camera_info: str | Path | None = None,
        scale: float | None = None,
    ) -> None:
        from rbcdd.io.depth import (
            TUM_DEPTH_SCALE,
            TUM_INTRINSICS,
            DepthFrame,
            png_frames,
            read_camera_info_yaml,
            read_depth_png,
            tum_frames,
        )

        self.path = Path(path)
        self.tum = self.path.is_dir() and (self.path / "depth.txt").is_file()
        if intrinsics and camera_info:
            raise LogError("give --intrinsics or --camera-info, not both")
        if scale is not None and not 1.0 <= scale <= 1e6:
            raise LogError(f"--depth-scale must be in [1, 1000000] units per metre; got {scale}")
        self.scale = scale if scale is not None else (TUM_DEPTH_SCALE if self.tum else 1000.0)
        if self.path.is_file():
            self._frames = [DepthFrame(0, self.path, None)]
        else:
            self._frames = tum_frames(self.path) if self.tum else png_frames(self.path)
        if not self._frames:
            raise LogError(f"{self.path.name}: no depth images")
        first = read_depth_png(self._frames[0].depth, self.scale)
        height, width = first.shape
        if camera_info is not None:
            self.intrinsics = read_camera_info_yaml(Path(camera_info))
        elif intrinsics is not None:
            from rbcdd.io.depth import parse_intrinsics

            self.intrinsics = parse_intrinsics(intrinsics, width, height)
        elif self.tum:
            self.intrinsics = TUM_INTRINSICS
        else:
            raise LogError(
                f"{self.path.name}: depth images need the camera's intrinsics: give "
                "--intrinsics fx,fy,cx,cy or --camera-info camera.yaml"
            )
        if (self.intrinsics.width, self.intrinsics.height) != (width, height):
            raise LogError(
                f"the depth images are {width}x{height}; the intrinsics are for "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )

    def topics(self) -> list[TopicInfo]:
        return [TopicInfo(PNG_TOPIC, DEPTH_MSGTYPE, len(self._frames), True, "depth images")]

    def depth_topic(self, topic: str | None) -> str:
        return choose_topic(self.topics(), topic, self.path.name)

    def frame_count(self, topic: str) -> int:
        return len(self._frames)

    def transforms(self) -> _NoTransforms:
        return _NoTransforms()

    def index(self, topic: str, progress: Any = None) -> list[Any]:
        """The frames, for :meth:`frame` (a folder is its own index)."""
        return list(self._frames)

    def frame(self, topic: str, i: int, query: FrameQuery | None = None) -> LogFrame:
        """The ``i``-th depth image (0-based) as a frame.

        Raises
        ------
        IndexError : there is no such image.
        """
        if not 0 <= i < len(self._frames):
            raise IndexError(f"{self.path.name} has {len(self._frames)} images; no image {i}")
        return self._decode(i, query or FrameQuery())

    def close(self) -> None:
        """Nothing to close."""

    def _decode(self, index: int, query: FrameQuery, decode: bool = True) -> LogFrame:
        f = self._frames[index]
        make = functools.partial(
            _image_scan, f, self.scale, self.intrinsics, query.frame or "optical", index
        )
        if not decode:
            return LogFrame(index, f.stamp_ns, PNG_TOPIC, OPTICAL_FRAME_ID, None, pending=make)
        try:
            scan = make()
        except ScanError as exc:
            return LogFrame(index, f.stamp_ns, PNG_TOPIC, "", None, str(exc))
        return LogFrame(index, f.stamp_ns, PNG_TOPIC, OPTICAL_FRAME_ID, scan)

    def frames(self, query: FrameQuery, decode: bool = True) -> Iterator[LogFrame]:
        self.depth_topic(query.topic)
        if query.heading_frame is not None:
            raise LogError("a folder of depth images records no transforms: no --heading-frame")
        first_ns = self._frames[0].stamp_ns
        step = 1.0 if not self.tum else 1e-9  # PNG folders count frames, TUM stamps are ns
        for index, f in enumerate(self._frames):
            if query.wanted(index, (f.stamp_ns - first_ns) * step):
                yield self._decode(index, query, decode)


def _image_scan(f: Any, scale: float, intrinsics: Any, frame: str, index: int) -> Scan:
    """The scan of one depth image on disk (and its colour image, when it has one).

    Raises
    ------
    ScanError : the image cannot be read or back-projected; the message names the file.
    """
    from rbcdd.io.arrays import make_scan
    from rbcdd.io.depth import backproject, read_colour, read_depth_png

    try:
        depth = read_depth_png(f.depth, scale)
        rgb = read_colour(f.rgb) if f.rgb is not None else None
        if rgb is not None and rgb.shape[:2] != depth.shape:
            rgb = None
        return make_scan(
            backproject(depth, intrinsics),
            frame=frame,
            rgb=rgb,
            sidecar={"frame_index": index, "stamp_ns": f.stamp_ns, "topic": PNG_TOPIC},
            path=str(f.depth),
            copy=False,  # back-projected here
        )
    except ScanError as exc:
        raise ScanError(f"{f.depth.name}: {exc}") from None
