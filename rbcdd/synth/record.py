"""Recording a simulated drive (:mod:`rbcdd.synth.drive`) as a robot would: a ROS1 or ROS2 bag.

What is recorded, with the stamps a robot's sensors give (their clocks do not tick together,
and each message reaches the bag a few milliseconds after its header stamp):

- the depth camera at ``camera_rate_hz``, in its optical frame
  ``camera_depth_optical_frame``: ``/camera/depth/points`` (``sensor_msgs/PointCloud2``,
  organized), or ``/camera/depth/image_raw`` (``sensor_msgs/Image``, ``16UC1`` millimetres)
  with ``/camera/depth/camera_info``, or ``/camera/depth/image_raw/compressedDepth``
  (``sensor_msgs/CompressedImage``, PNG) with the same CameraInfo;
- ``/odom`` (``nav_msgs/Odometry``, ``odom`` → ``base_link``) at ``odom_rate_hz``, drifting in
  yaw by ``odom_drift_deg`` over the drive, and the same transform on ``/tf``;
- ``map`` → ``odom`` on ``/tf`` at ``tf_rate_hz``, as a localizer corrects that drift: the
  map pose of the robot is always the true one;
- ``/tf_static``: ``base_link`` → ``camera_link`` (the mount) and ``camera_link`` →
  ``camera_depth_optical_frame``.

The truth goes into a sidecar beside the bag (``drive.json`` beside ``drive.bag`` or the ROS2
folder ``drive/``): the drive's modules with each door's centre in the map frame, and every
camera frame's index, stamp, camera pose in the map, heading and the doors in its view.
"""

from __future__ import annotations

import heapq
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ParamError
from rbcdd.scan import body_to_optical
from rbcdd.synth.drive import Drive, DriveFrame, drive_truth, render_frames

FORMATS = ("ros1", "ros2", "mcap")
"""Bag formats :func:`write_drive` writes."""

DEPTH_KINDS = ("points", "image", "compressed")
"""How the depth camera is recorded."""

TOPICS = {
    "points": "/camera/depth/points",
    "image": "/camera/depth/image_raw",
    "compressed": "/camera/depth/image_raw/compressedDepth",
    "camera_info": "/camera/depth/camera_info",
    "odom": "/odom",
    "tf": "/tf",
    "tf_static": "/tf_static",
}
OPTICAL_FRAME = "camera_depth_optical_frame"
EPOCH_NS = 1_700_000_000 * 10**9
"""The drives' clock starts here (a Unix time in 2023), so stamps look like a robot's."""
_LATENCY_NS = (4_000_000, 30_000_000)  # header stamp to bag time

Progress = Callable[[int, int], None]


def _quaternion(yaw_deg: float, pitch_deg: float = 0.0) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of ``R_z(yaw) R_y(pitch)``."""
    y, p = math.radians(yaw_deg) / 2, math.radians(pitch_deg) / 2
    cy, sy, cp, sp = math.cos(y), math.sin(y), math.cos(p), math.sin(p)
    return (-sy * sp, cy * sp, sy * cp, cy * cp)


def _optical_quaternion() -> tuple[float, float, float, float]:
    """The rotation from the camera's body frame to its optical frame (x right, y down, z
    forward), as a quaternion: R = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]] maps optical to body."""
    return (-0.5, 0.5, -0.5, 0.5)


def _transform(parent: str, child: str, stamp: int, xyz: Any, q: Any) -> Any:
    from rbcdd.io.ros_transforms import StampedTransform

    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in q)
    return StampedTransform(parent, child, int(stamp), (x, y, z), (qx, qy, qz, qw))


def _odometry(drive: Drive, t: float) -> tuple[float, float, float]:
    """The odometry's pose of ``base_link`` in ``odom`` at ``t`` (its yaw error grows as the
    drive goes): ``(x, y, yaw_deg)``."""
    x, y, yaw = (float(v) for v in drive.base_pose(t))
    x0, y0, _ = (float(v) for v in drive.base_pose(0.0))
    err = float(drive.odom_error_deg(t))
    c, s = math.cos(math.radians(err)), math.sin(math.radians(err))
    # the drifted path turns about the start by the error so far
    dx, dy = x - x0, y - y0
    xd, yd, yawd = x0 + c * dx - s * dy, y0 + s * dx + c * dy, yaw + err
    ox, oy, oyaw = drive.odom_origin
    co, so = math.cos(math.radians(oyaw)), math.sin(math.radians(oyaw))
    rx, ry = xd - ox, yd - oy
    return co * rx + so * ry, -so * rx + co * ry, yawd - oyaw


def _map_odom(drive: Drive, t: float) -> tuple[float, float, float]:
    """``map`` → ``odom`` at ``t``: what makes map → odom → base_link the true pose."""
    bx, by, byaw = (float(v) for v in drive.base_pose(t))
    ox, oy, oyaw = _odometry(drive, t)
    yaw = byaw - oyaw
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    return bx - (c * ox - s * oy), by - (s * ox + c * oy), yaw


def _events(
    drive: Drive, n_frames: int, rng: np.random.Generator
) -> Iterator[tuple[int, str, Any]]:
    """Every message to record as ``(bag time ns, kind, payload)``, in bag-time order."""
    heap: list[tuple[int, int, str, Any]] = []
    n = 0

    def push(stamp: int, kind: str, payload: Any) -> None:
        nonlocal n
        lag = int(rng.integers(*_LATENCY_NS))
        heapq.heappush(heap, (stamp + lag, n, kind, payload))
        n += 1

    push(EPOCH_NS, "static", None)
    cameras = drive.camera_times_s()[:n_frames]
    duration = min(drive.duration_s, float(cameras[-1]) + 0.5) if len(cameras) else 0.0
    for t in np.arange(0.0, duration, 1.0 / drive.odom_rate_hz):
        push(EPOCH_NS + int(t * 1e9), "odom", float(t))
    for t in np.arange(0.0, duration, 1.0 / drive.tf_rate_hz):
        push(EPOCH_NS + int(t * 1e9) + 1_000_000, "map_odom", float(t))
    for i, t in enumerate(cameras):
        push(EPOCH_NS + int(t * 1e9), "camera", i)
    while heap:
        when, _, kind, payload = heapq.heappop(heap)
        yield when, kind, payload


class _Bag:
    """A rosbags writer of either kind, with the connections of a drive."""

    def __init__(self, path: Path, fmt: str, depth: str) -> None:
        from rbcdd.io.bag import CAMERA_INFO, COMPRESSED, IMAGE, ODOMETRY, POINTS, TF

        self.fmt = fmt
        self.ts = _typestore(fmt)
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            self.writer: Any = Writer1(path)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.writer.open()
        depth_type = {"points": POINTS, "image": IMAGE, "compressed": COMPRESSED}[depth]
        self.conns = {
            "depth": self._add(TOPICS[depth], depth_type),
            "odom": self._add(TOPICS["odom"], ODOMETRY),
            "tf": self._add(TOPICS["tf"], TF),
            "tf_static": self._add(TOPICS["tf_static"], TF),
        }
        if depth != "points":
            self.conns["camera_info"] = self._add(TOPICS["camera_info"], CAMERA_INFO)

    def _add(self, topic: str, msgtype: str) -> Any:
        return self.writer.add_connection(topic, msgtype, typestore=self.ts)

    def write(self, name: str, when: int, msg: Any) -> None:
        conn = self.conns[name]
        if self.fmt == "ros1":
            data = self.ts.serialize_ros1(msg, conn.msgtype)
        else:
            data = self.ts.serialize_cdr(msg, conn.msgtype)
        self.writer.write(conn, when, data)

    def close(self) -> None:
        self.writer.close()


def _typestore(fmt: str) -> Any:
    """The type store a bag of ``fmt`` is written with: ROS2 Humble's, or for ROS1 Noetic's
    with ``tf2_msgs/msg/TFMessage`` (which it lacks) registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if fmt != "ros1":
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    return ts


def bag_path(out: Path, fmt: str) -> Path:
    """Where :func:`write_drive` puts the bag for ``out``: ``out`` itself for ROS2 (a folder),
    ``out.bag`` for ROS1 (unless it ends in ``.bag`` already)."""
    if fmt == "ros1":
        return out if out.suffix == ".bag" else out.with_name(out.name + ".bag")
    return out


def write_drive(
    out: str | Path,
    drive: Drive,
    *,
    fmt: str = "ros1",
    depth: str = "points",
    frames: int | None = None,
    progress: Progress | None = None,
) -> Path:
    """Record ``drive`` as a bag at ``out`` (see :func:`bag_path`), with its truth beside it.

    Parameters
    ----------
    out : the bag's path.
    drive : the drive.
    fmt : "ros1", "ros2" (sqlite3) or "mcap".
    depth : "points" (PointCloud2), "image" (16UC1 Image and CameraInfo) or "compressed"
        (compressedDepth CompressedImage and CameraInfo).
    frames : at most this many camera frames (the drive is cut short after them).
    progress : ``progress(done, total)`` as camera frames are written.

    Returns
    -------
    Path : the bag.

    Raises
    ------
    ParamError : an unknown format or depth kind, or a bag that exists already.
    """
    if fmt not in FORMATS:
        raise ParamError(f"format must be one of {', '.join(FORMATS)}; got {fmt!r}")
    if depth not in DEPTH_KINDS:
        raise ParamError(f"depth must be one of {', '.join(DEPTH_KINDS)}; got {depth!r}")
    path = bag_path(Path(out), fmt)
    if path.exists():
        raise ParamError(f"{path} exists already; choose another name or remove it")
    path.parent.mkdir(parents=True, exist_ok=True)
    n_frames = (
        len(drive.camera_times_s()) if frames is None else min(frames, len(drive.camera_times_s()))
    )
    rng = np.random.default_rng(drive.seed + 2)
    bag = _Bag(path, fmt, depth)
    rendered = render_frames(drive, n_frames)
    truth_frames: list[dict[str, Any]] = []
    try:
        for when, kind, payload in _events(drive, n_frames, rng):
            if kind == "camera":
                frame = next(rendered)
                stamp = EPOCH_NS + int(frame.t_s * 1e9)
                _write_camera(bag, depth, drive, frame, stamp, when)
                truth_frames.append(_frame_truth(drive, frame, stamp))
                if progress is not None:
                    progress(len(truth_frames), n_frames)
            else:
                _write_motion(bag, drive, kind, payload, when)
    finally:
        bag.close()
    truth = {
        **drive_truth(drive),
        "bag": path.name,
        "format": fmt,
        "depth": depth,
        "topic": TOPICS[depth],
    }
    truth["frames"] = truth_frames
    side = path.with_suffix(".json") if fmt == "ros1" else path.with_name(path.name + ".json")
    side.write_text(json.dumps(truth, indent=1) + "\n", encoding="utf-8")
    return path


def _write_camera(
    bag: _Bag, depth: str, drive: Drive, frame: DriveFrame, stamp: int, when: int
) -> None:
    from rbcdd.io.depth import Intrinsics
    from rbcdd.io.ros_messages import (
        depth_compressed,
        depth_image,
        intrinsics_camera_info,
        points_pointcloud2,
    )

    optical = body_to_optical(frame.points)
    if depth == "points":
        bag.write("depth", when, points_pointcloud2(optical, None, OPTICAL_FRAME, stamp, bag.ts))
        return
    cam = drive.camera
    intr = Intrinsics(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height)
    z = optical[..., 2]
    bag.write("camera_info", when, intrinsics_camera_info(intr, OPTICAL_FRAME, stamp, bag.ts))
    if depth == "image":
        msg = depth_image(z, "16UC1", OPTICAL_FRAME, stamp, bag.ts)
    else:
        msg = depth_compressed(z, "16UC1", OPTICAL_FRAME, stamp, bag.ts)
    bag.write("depth", when + 1, msg)


def _write_motion(bag: _Bag, drive: Drive, kind: str, t: Any, when: int) -> None:
    from rbcdd.io.ros_transforms import odometry_message, tf_message

    if kind == "static":
        mx, my, mz = drive.mount_xyz_m
        mount = _transform(
            "base_link",
            "camera_link",
            EPOCH_NS,
            (mx, my, mz),
            _quaternion(drive.mount_yaw_deg, drive.mount_pitch_deg),
        )
        optical = _transform(
            "camera_link", OPTICAL_FRAME, EPOCH_NS, (0, 0, 0), _optical_quaternion()
        )
        bag.write("tf_static", when, tf_message([mount, optical], bag.ts))
        return
    stamp = EPOCH_NS + int(t * 1e9)
    if kind == "odom":
        x, y, yaw = _odometry(drive, t)
        odom = _transform("odom", "base_link", stamp, (x, y, 0.0), _quaternion(yaw))
        bag.write("odom", when, odometry_message(odom, bag.ts))
        bag.write("tf", when, tf_message([odom], bag.ts))
        return
    x, y, yaw = _map_odom(drive, t)
    bag.write(
        "tf",
        when,
        tf_message([_transform("map", "odom", stamp, (x, y, 0.0), _quaternion(yaw))], bag.ts),
    )


def _frame_truth(drive: Drive, frame: DriveFrame, stamp: int) -> dict[str, Any]:
    pose = frame.pose
    return {
        "index": frame.index,
        "stamp_ns": stamp,
        "camera_map": [round(pose.x, 4), round(pose.y, 4), round(pose.z, 4)],
        "camera_yaw_deg": round(pose.heading_deg, 3),
        "heading_deg": round((pose.heading_deg + 45.0) % 90.0 - 45.0, 3),
        "pitch_deg": round(pose.pitch_deg, 3),
        "leaf_seen_m": {str(k): round(v, 4) for k, v in sorted(frame.leaf_seen_m.items())},
    }
