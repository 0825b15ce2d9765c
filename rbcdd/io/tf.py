"""Transforms over time: where the camera was, in the map or odometry frame, at each scan.

A robot log carries its frame tree as a stream of :class:`~rbcdd.io.ros_messages.StampedTransform`
(``/tf``: edges that move, such as ``odom -> base_link``; ``/tf_static``: edges that do not,
such as ``base_link -> camera_link``). :class:`TransformBuffer` keeps them and answers
"``T_target_source`` at time t", as tf2's buffer does: the tree is walked from one frame to the
other, each moving edge interpolated between its samples around t (linear in translation,
spherical in rotation).

The rest is what turns such a pose into rbcdd's inputs: :func:`yaw_deg` (a heading, degrees,
counter-clockwise about +z) and :func:`body_pose` (a camera's optical-frame pose turned into its
body-frame pose, x forward, y left, z up, as :func:`rbcdd.scan.optical_to_body` converts points).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.ros_transforms import StampedTransform, quaternion_matrix
from rbcdd.scan import wrap_deg

DEFAULT_TOLERANCE_NS = 50_000_000
"""How far (50 ms) before an edge's first sample or after its last a lookup may still take
that sample."""

OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""``R_body_optical``, (3, 3): a camera's optical-frame coordinates (x right, y down, z forward)
to its body frame (x forward, y left, z up): ``x_b = z_o``, ``y_b = -x_o``, ``z_b = -y_o``, as
:func:`rbcdd.scan.optical_to_body` does to points."""
OPTICAL_TO_BODY.setflags(write=False)

Edge = tuple[str, str]
"""``(parent, child)``."""


def _frame(name: str) -> str:
    return str(name).lstrip("/")


@dataclass(frozen=True)
class _Samples:
    """One moving edge's samples, sorted by time, one per stamp."""

    stamps: np.ndarray  # (n,) int64 ns
    translations: np.ndarray  # (n, 3) float64 m
    rotations: np.ndarray  # (n, 4) float64 unit quaternions, x y z w


def _rigid(translation: np.ndarray, xyzw: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = quaternion_matrix(xyzw)
    out[:3, 3] = translation
    return out


def _inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, f: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (x, y, z, w), ``f`` in [0, 1].

    Takes the shorter way round (``q`` and ``-q`` are the same rotation).
    """
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly equal: sin θ → 0; linear is exact to rounding here
        q = q0 + f * (q1 - q0)
    else:
        theta = math.acos(dot)
        q = (math.sin((1.0 - f) * theta) * q0 + math.sin(f * theta) * q1) / math.sin(theta)
    return q / np.linalg.norm(q)


class TransformBuffer:
    """A frame tree over time, from ``/tf`` and ``/tf_static``.

    Transforms may be added in any order; each moving edge keeps its samples as sorted numpy
    arrays (built on the first lookup after an add), so a log's hundred thousand transforms
    cost a sort, not a Python object per lookup. Two samples of one edge at the same stamp: the
    one added last counts. An edge added as static is valid at any time and takes precedence
    over moving samples of the same edge. Frame ids lose a leading ``"/"``.
    """

    def __init__(self) -> None:
        self._pending: dict[Edge, list[StampedTransform]] = {}
        self._samples: dict[Edge, _Samples] = {}
        self._static: dict[Edge, np.ndarray] = {}

    def add(self, t: StampedTransform, static: bool = False) -> None:
        """Add ``T_parent_child`` at ``t.stamp_ns`` (or for all time, when ``static``).

        Raises
        ------
        ScanError
            For a transform from a frame to itself.
        """
        edge = (_frame(t.parent), _frame(t.child))
        if edge[0] == edge[1]:
            raise ScanError(f"transform from {edge[0]!r} to itself")
        if static:
            self._static[edge] = t.matrix()
        else:
            self._pending.setdefault(edge, []).append(t)

    def frames(self) -> set[str]:
        """Every frame any edge names."""
        return {f for edge in self._all_edges() for f in edge}

    def edges(self) -> list[Edge]:
        """Every ``(parent, child)`` edge, static or moving, sorted."""
        return sorted(self._all_edges())

    def is_static(self, parent: str, child: str) -> bool:
        """Whether the edge ``parent -> child`` was added as static."""
        return (_frame(parent), _frame(child)) in self._static

    def stamp_range(self, parent: str, child: str) -> tuple[int, int] | None:
        """First and last stamp (ns) of a moving edge; None for a static or unknown edge."""
        edge = (_frame(parent), _frame(child))
        if edge in self._static:
            return None
        self._consolidate()
        samples = self._samples.get(edge)
        if samples is None:
            return None
        return int(samples.stamps[0]), int(samples.stamps[-1])

    def lookup(
        self,
        target: str,
        source: str,
        stamp_ns: int,
        tolerance_ns: int = DEFAULT_TOLERANCE_NS,
    ) -> np.ndarray:
        """``T_target_source`` at ``stamp_ns``: maps a point in ``source`` into ``target``.

        Parameters
        ----------
        target, source : str
            Frame ids; edges are used in either direction. The same frame gives the identity.
        stamp_ns : int
            Integer nanoseconds.
        tolerance_ns : int
            How far before a moving edge's first sample or after its last the stamp may be;
            there the nearest sample is taken. Between samples the edge is interpolated,
            however far apart they are.

        Returns
        -------
        (4, 4) float64
            The homogeneous transform, metres.

        Raises
        ------
        LookupError
            Naming the unknown frames, frames with no path between them, or the edge whose
            samples do not reach ``stamp_ns`` and by how much.
        """
        target, source = _frame(target), _frame(source)
        if tolerance_ns < 0:
            raise ValueError(f"tolerance_ns must be ≥ 0; got {tolerance_ns}")
        if target == source:
            return np.eye(4)
        self._consolidate()
        known = self.frames()
        unknown = [f for f in dict.fromkeys((target, source)) if f not in known]
        if unknown:
            listed = ", ".join(sorted(known)[:12]) + (" ..." if len(known) > 12 else "")
            raise LookupError(
                f"unknown frame{'s' if len(unknown) > 1 else ''} "
                f"{', '.join(repr(f) for f in unknown)} (known: {listed or 'none'})"
            )
        T = np.eye(4)
        for a, b in self._path(target, source):
            T = T @ self._step(a, b, int(stamp_ns), int(tolerance_ns))
        return T

    # ----------------------------------------------------------------------------------------

    def _all_edges(self) -> set[Edge]:
        return set(self._static) | set(self._samples) | set(self._pending)

    def _consolidate(self) -> None:
        """Merge the transforms added since the last lookup into each edge's sorted arrays."""
        for edge, added in self._pending.items():
            stamps = np.array([t.stamp_ns for t in added], dtype=np.int64)
            trans = np.array([t.translation for t in added], dtype=np.float64).reshape(-1, 3)
            rots = np.array([t.rotation_xyzw for t in added], dtype=np.float64).reshape(-1, 4)
            rots /= np.linalg.norm(rots, axis=1, keepdims=True)
            if (old := self._samples.get(edge)) is not None:
                stamps = np.concatenate([old.stamps, stamps])
                trans = np.concatenate([old.translations, trans])
                rots = np.concatenate([old.rotations, rots])
            order = np.argsort(stamps, kind="stable")
            stamps, trans, rots = stamps[order], trans[order], rots[order]
            # of samples at one stamp, the stable sort leaves the one added last at the end
            last = np.r_[stamps[1:] != stamps[:-1], True]
            self._samples[edge] = _Samples(stamps[last], trans[last], rots[last])
        self._pending.clear()

    def _path(self, target: str, source: str) -> list[Edge]:
        """The steps ``(a, b)`` from target to source, each to be applied as ``T_a_b``."""
        neighbours: dict[str, set[str]] = {}
        for parent, child in self._all_edges():
            neighbours.setdefault(parent, set()).add(child)
            neighbours.setdefault(child, set()).add(parent)
        came_from: dict[str, str] = {target: target}
        todo = deque([target])
        while todo:
            frame = todo.popleft()
            if frame == source:
                break
            for nxt in sorted(neighbours[frame]):
                if nxt not in came_from:
                    came_from[nxt] = frame
                    todo.append(nxt)
        if source not in came_from:
            raise LookupError(
                f"no transform between {target!r} and {source!r}: they are in separate trees"
            )
        steps = []
        frame = source
        while frame != target:
            steps.append((came_from[frame], frame))
            frame = came_from[frame]
        return steps[::-1]

    def _step(self, a: str, b: str, stamp: int, tolerance: int) -> np.ndarray:
        if (a, b) in self._static or (a, b) in self._samples:
            return self._edge(a, b, stamp, tolerance)
        return _inverse(self._edge(b, a, stamp, tolerance))

    def _edge(self, parent: str, child: str, stamp: int, tolerance: int) -> np.ndarray:
        """``T_parent_child`` at ``stamp``, from the edge's own samples."""
        if (static := self._static.get((parent, child))) is not None:
            return static
        s = self._samples[(parent, child)]
        n = len(s.stamps)
        i = int(np.searchsorted(s.stamps, stamp, side="left"))
        if i < n and int(s.stamps[i]) == stamp:
            return _rigid(s.translations[i], s.rotations[i])
        if i == 0 or i == n:
            j = 0 if i == 0 else n - 1
            off = abs(int(s.stamps[j]) - stamp)
            if off > tolerance:
                where = "before its first" if i == 0 else "after its last"
                raise LookupError(
                    f"transform {parent!r} -> {child!r}: stamp {stamp} is {off / 1e6:.1f} ms "
                    f"{where} sample ({int(s.stamps[j])}); the tolerance is "
                    f"{tolerance / 1e6:.1f} ms"
                )
            return _rigid(s.translations[j], s.rotations[j])
        t0, t1 = int(s.stamps[i - 1]), int(s.stamps[i])
        f = (stamp - t0) / (t1 - t0)
        translation = (1.0 - f) * s.translations[i - 1] + f * s.translations[i]
        return _rigid(translation, slerp(s.rotations[i - 1], s.rotations[i], f))


def yaw_deg(R: np.ndarray) -> float:
    """The yaw of a rotation: the angle of its rotated x axis about +z, degrees in [-180, 180).

    Counter-clockwise seen from above (+z), 0 along +x; a rotation's roll and pitch do not
    change it unless they tip the x axis to vertical. For a camera's optical-frame pose, take
    :func:`body_pose` first (its optical x axis points right, not forward).

    Raises
    ------
    ScanError
        When the rotated x axis is vertical (the yaw is undefined).
    """
    m = np.asarray(R, dtype=np.float64)
    if m.shape != (3, 3):
        raise ScanError(f"a rotation must be (3, 3); got shape {m.shape}")
    x, y = float(m[0, 0]), float(m[1, 0])
    if math.hypot(x, y) < 1e-9:
        raise ScanError("yaw is undefined: the rotated x axis is vertical")
    return wrap_deg(math.degrees(math.atan2(y, x)))


def body_pose(T_target_optical: np.ndarray) -> np.ndarray:
    """A camera's body-frame pose from its optical-frame pose: ``T_target_body``.

    ``T_target_body = T_target_optical @ T_optical_body``, with ``T_optical_body`` the rotation
    :data:`OPTICAL_TO_BODY` transposed: the camera's origin is the same, its axes are x forward,
    y left, z up.
    """
    T = np.asarray(T_target_optical, dtype=np.float64)
    if T.shape != (4, 4):
        raise ScanError(f"a pose must be (4, 4); got shape {T.shape}")
    optical_body = np.eye(4)
    optical_body[:3, :3] = OPTICAL_TO_BODY.T
    return T @ optical_body
