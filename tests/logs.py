"""Small robot logs for the tests, made by the simulator (``rbcdd.synth.drive``): a drive with
a 160 x 120 camera (fast to render and to read), recorded in each format and message kind,
and bags built by hand for the cases the recorder never makes (two depth topics, no
CameraInfo)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.synth.drive import Drive, random_drive
from rbcdd.synth.record import OPTICAL_FRAME, write_drive
from rbcdd.synth.sensor import Camera

SMALL_CAMERA = Camera(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)


def small_drive(seed: int = 4, frames_rate_hz: float = 15.0, drift: float = 0.0) -> Drive:
    """A drive with a small camera and clean depth (so round trips compare exactly)."""
    from rbcdd.synth.sensor import NoiseModel

    drive = random_drive(seed, 3, camera_rate_hz=frames_rate_hz, odom_drift_deg=drift)
    return dataclasses.replace(drive, camera=SMALL_CAMERA, noise=NoiseModel(kind="none"))


def record(tmp: Path, fmt: str, depth: str, frames: int = 6, seed: int = 4) -> tuple[Path, Drive]:
    """A small drive recorded at ``tmp/drive`` (``.bag`` for ROS1)."""
    drive = small_drive(seed)
    return write_drive(
        tmp / f"drive_{fmt}_{depth}", drive, fmt=fmt, depth=depth, frames=frames
    ), drive


def hand_bag(path: Path, topics: dict[str, str], n: int = 3) -> Path:
    """A ROS2 bag holding ``n`` small messages on each topic (``topic -> "points" | "image"``),
    and no CameraInfo."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from rbcdd.io.ros_messages import depth_image, points_pointcloud2

    ts = get_typestore(Stores.ROS2_HUMBLE)
    xyz = np.stack(np.meshgrid(np.linspace(-1, 1, 20), np.linspace(-1, 1, 15)), axis=-1)
    pts = np.concatenate([xyz, np.full((15, 20, 1), 2.0)], axis=-1).astype(np.float32)
    with Writer(path, version=9) as w:
        conns: dict[str, Any] = {}
        for topic, kind in topics.items():
            msgtype = "sensor_msgs/msg/PointCloud2" if kind == "points" else "sensor_msgs/msg/Image"
            conns[topic] = (w.add_connection(topic, msgtype, typestore=ts), kind, msgtype)
        for i in range(n):
            stamp = 1_700_000_000_000_000_000 + i * 66_000_000
            for conn, kind, msgtype in conns.values():
                if kind == "points":
                    msg = points_pointcloud2(pts, None, OPTICAL_FRAME, stamp, ts)
                else:
                    msg = depth_image(pts[..., 2], "16UC1", OPTICAL_FRAME, stamp, ts)
                w.write(conn, stamp + 5_000_000, ts.serialize_cdr(msg, msgtype))
    return path


def door_drive(tmp: Path, depth: str = "image") -> Path:
    """A short drive past a closed door, a half-open one and a closed one, its odometry
    drifting by 5° in yaw over the run, with a full 640 x 480 camera at 2 Hz (26 frames), so
    the detector sees each door from about ten positions."""
    drive = random_drive(
        11, 3, camera_rate_hz=2.0, odom_drift_deg=5.0, states=("closed", "half_open", "closed")
    )
    return write_drive(tmp / "doors", drive, fmt="ros1", depth=depth)
