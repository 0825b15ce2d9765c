"""Transforms in ROS messages, both ways: ``tf2_msgs/TFMessage`` and ``nav_msgs/Odometry`` as
:class:`StampedTransform` objects (where the camera was), for messages as ``rosbags``
deserializes them and built for a ``rosbags`` typestore (:mod:`rbcdd.io.ros_messages` holds the
depth messages and the helpers both share). Every malformed transform ends in one
:class:`~rbcdd.errors.ScanError` that says what is wrong."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.ros_messages import _header, _make, stamp_ns

if TYPE_CHECKING:
    from collections.abc import Iterable

    from rosbags.typesys.store import Typestore


def quaternion_matrix(xyzw: Iterable[float] | np.ndarray) -> np.ndarray:
    """The (3, 3) rotation of a quaternion ``(x, y, z, w)`` (normalized here)."""
    q = np.asarray(xyzw, dtype=np.float64)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class StampedTransform:
    """Where frame ``child`` is in frame ``parent`` at one time: ``T_parent_child``.

    A point ``p`` in ``child`` is ``R p + t`` in ``parent`` (tf's convention: a transform's
    ``header.frame_id`` is the parent, its ``child_frame_id`` the child).

    Attributes
    ----------
    parent, child : str
        Frame ids.
    stamp_ns : int
        Integer nanoseconds.
    translation : (x, y, z) float
        Metres, the child's origin in the parent frame.
    rotation_xyzw : (x, y, z, w) float
        Unit quaternion of the child's orientation in the parent frame (normalized by
        :meth:`matrix`; a zero or non-finite one is refused).
    """

    parent: str
    child: str
    stamp_ns: int
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.translation)
        q = tuple(float(v) for v in self.rotation_xyzw)
        edge = f"transform {self.parent!r} -> {self.child!r}"
        if len(t) != 3 or not all(math.isfinite(v) for v in t):
            raise ScanError(f"{edge}: translation must be three finite numbers; got {t}")
        if len(q) != 4 or not all(math.isfinite(v) for v in q):
            raise ScanError(f"{edge}: rotation must be four finite numbers (x, y, z, w); got {q}")
        if math.sqrt(sum(v * v for v in q)) < 1e-9:
            raise ScanError(f"{edge}: rotation is a zero quaternion")
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "rotation_xyzw", q)
        object.__setattr__(self, "stamp_ns", int(self.stamp_ns))

    def matrix(self) -> np.ndarray:
        """The (4, 4) homogeneous ``T_parent_child`` (metres)."""
        out = np.eye(4)
        out[:3, :3] = quaternion_matrix(self.rotation_xyzw)
        out[:3, 3] = self.translation
        return out


def _frame_id(name: Any) -> str:
    # ROS1 bags often carry tf's old "/frame" spelling; tf2 has none
    return str(name).lstrip("/")


def tf_transforms(msg: Any) -> list[StampedTransform]:
    """The transforms of a ``tf2_msgs/msg/TFMessage`` (``/tf`` or ``/tf_static``).

    Frame ids lose a leading ``"/"``.

    Raises
    ------
    ScanError
        For an empty frame id or a zero or non-finite rotation.
    """
    out = []
    for t in msg.transforms:
        parent, child = _frame_id(t.header.frame_id), _frame_id(t.child_frame_id)
        if not parent or not child:
            raise ScanError(
                f"TFMessage has a transform with an empty frame id ({parent!r} -> {child!r})"
            )
        tr, q = t.transform.translation, t.transform.rotation
        out.append(
            StampedTransform(
                parent, child, stamp_ns(t.header), (tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w)
            )
        )
    return out


def _vector3(typestore: Typestore, xyz: Iterable[float], msgtype: str) -> Any:
    x, y, z = (float(v) for v in xyz)
    return _make(typestore, msgtype, x=x, y=y, z=z)


def _quaternion(typestore: Typestore, xyzw: Iterable[float]) -> Any:
    x, y, z, w = (float(v) for v in xyzw)
    return _make(typestore, "geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)


def tf_message(transforms: Iterable[StampedTransform], typestore: Typestore) -> Any:
    """Encode transforms as a ``tf2_msgs/msg/TFMessage`` of ``typestore``."""
    stamped = [
        _make(
            typestore,
            "geometry_msgs/msg/TransformStamped",
            header=_header(typestore, t.parent, t.stamp_ns),
            child_frame_id=t.child,
            transform=_make(
                typestore,
                "geometry_msgs/msg/Transform",
                translation=_vector3(typestore, t.translation, "geometry_msgs/msg/Vector3"),
                rotation=_quaternion(typestore, t.rotation_xyzw),
            ),
        )
        for t in transforms
    ]
    return _make(typestore, "tf2_msgs/msg/TFMessage", transforms=stamped)


def odometry_transform(msg: Any) -> StampedTransform:
    """The pose of a ``nav_msgs/msg/Odometry``: ``T_{header.frame_id}_{child_frame_id}``.

    Raises
    ------
    ScanError
        For an empty frame id or a zero or non-finite orientation.
    """
    parent, child = _frame_id(msg.header.frame_id), _frame_id(msg.child_frame_id)
    if not parent or not child:
        raise ScanError(f"Odometry has an empty frame id ({parent!r} -> {child!r})")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return StampedTransform(
        parent, child, stamp_ns(msg.header), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)
    )


def odometry_message(transform: StampedTransform, typestore: Typestore) -> Any:
    """Encode a pose as a ``nav_msgs/msg/Odometry`` of ``typestore``; twist and covariances 0."""
    pose = _make(
        typestore,
        "geometry_msgs/msg/Pose",
        position=_vector3(typestore, transform.translation, "geometry_msgs/msg/Point"),
        orientation=_quaternion(typestore, transform.rotation_xyzw),
    )
    twist = _make(
        typestore,
        "geometry_msgs/msg/Twist",
        linear=_vector3(typestore, (0, 0, 0), "geometry_msgs/msg/Vector3"),
        angular=_vector3(typestore, (0, 0, 0), "geometry_msgs/msg/Vector3"),
    )
    return _make(
        typestore,
        "nav_msgs/msg/Odometry",
        header=_header(typestore, transform.parent, transform.stamp_ns),
        child_frame_id=transform.child,
        pose=_make(
            typestore, "geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)
        ),
        twist=_make(
            typestore,
            "geometry_msgs/msg/TwistWithCovariance",
            twist=twist,
            covariance=np.zeros(36),
        ),
    )
