"""Doors across frames: the detections of a robot log fused into door tracks in a fixed frame.

A robot passes a door and sees it from a dozen positions; single verdicts flicker at the edges
of the view and at grazing angles. :class:`DoorMap` takes each frame's doors (the
``rbcdd detect --json`` object: centre and normal in the camera's frame) with the camera's pose
in a fixed frame (``odom`` or ``map``, from the log's transforms), moves them there and
associates them into :class:`DoorTrack` objects: two detections belong to the same door when
their centres agree along the wall and across it, and their normals, within
:class:`TrackParams`' tolerances.

Each frame's view is kept too (its pose, the directions its image spans, and a coarse image of
its nearest returns), so that every track counts the frames whose view and range covered it,
whatever the verdict, before and after it was first seen: a door in view that the detector did
not find counts against ``closed``. A door never detected makes no track.

The heading carried by odometry (:class:`HeadingPrior`): the odometry's yaw is relative to where
it started and says nothing of the walls, but in its frame the walls keep one orientation; the
orientation that the earlier frames' headings, confirmed on their own walls, agree on, turned
by the camera's yaw, is the prior for the next frame (given to the detector as its heading,
which it refines on the scan's own walls).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rbcdd.params import TrackParams

COARSE = (24, 32)
"""Rows, columns of the coarse image of a frame's nearest returns."""
VIEW_SAMPLES = 6000
"""About how many of a frame's points (evenly strided) its view is built from."""


@dataclass(frozen=True)
class Detection:
    """One door of one frame, in the fixed frame.

    Attributes
    ----------
    frame, stamp_ns : the frame that saw it.
    centre : (3,) the door's centre, metres.
    normal : (3,) its plane's normal, horizontal, unit, towards the camera that saw it.
    width_m, height_m : its size as the detector estimated it, metres.
    clipped_left, clipped_right : whether that edge of its width was hidden (by the image's
        border, missing returns or an occluder), so that its place there is an estimate; left
        is the camera's left, facing the door.
    share : the share of its estimated width in view, 0-1.
    """

    frame: int
    stamp_ns: int
    centre: np.ndarray
    normal: np.ndarray
    width_m: float
    height_m: float
    clipped_left: bool
    clipped_right: bool
    share: float

    @property
    def left(self) -> np.ndarray:
        """(3,) the camera's left along the door's plane, unit."""
        return np.cross(self.normal, (0.0, 0.0, 1.0))

    def edge(self, side: str) -> np.ndarray:
        """(3,) the middle of its ``"left"`` or ``"right"`` edge, metres."""
        sign = 1.0 if side == "left" else -1.0
        return self.centre + sign * self.width_m / 2 * self.left


@dataclass
class DoorTrack:
    """One door, as the frames that saw it agree on it.

    Its edges are fused side by side: each edge where the frames saw it (not clipped), so a
    door whose near edge hides behind its jamb in some frames and its far edge in others is
    still measured; an edge never seen is placed, as each frame placed it, a standard door's
    width from the other.

    Attributes
    ----------
    id : 0-based, in order of first detection.
    seen : its detections, in the order of their frames.
    frames_in_view : the frames whose view and range covered the track, and those that saw it
        (set by :meth:`DoorMap.finish`).
    """

    id: int
    seen: list[Detection] = field(default_factory=list)
    frames_in_view: int = 0
    _sides: dict[str, list[np.ndarray]] = field(
        default_factory=lambda: {"left": [], "right": []}, repr=False
    )
    _cached: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def add(self, d: Detection) -> None:
        """One more detection of this door."""
        self.seen.append(d)
        for side, clipped in (("left", d.clipped_left), ("right", d.clipped_right)):
            if not clipped:
                self._sides[side].append(d.edge(side))
        self._cached.clear()

    def _edges(self, side: str) -> np.ndarray:
        """(n, 3) the ``side`` edges of the detections that saw that edge."""
        return np.asarray(self._sides[side]).reshape(-1, 3)

    @property
    def measured(self) -> bool:
        """Whether both edges of its width were seen (in one frame or in different frames)."""
        return bool(self._sides["left"]) and bool(self._sides["right"])

    @property
    def position(self) -> np.ndarray:
        """(3,) the door's centre, metres: midway between its fused edges when both were seen,
        else the median of the detections' centres."""
        if "position" not in self._cached:
            centres = np.asarray([d.centre for d in self.seen])
            if not self.measured:
                mid = np.median(centres, axis=0)
            else:
                left, right = self._edges("left"), self._edges("right")
                mid = (np.median(left, axis=0) + np.median(right, axis=0)) / 2
                mid[2] = float(np.median(centres[:, 2]))
            self._cached["position"] = mid
        return self._cached["position"]

    @property
    def normal(self) -> np.ndarray:
        """(3,) the mean of the detections' normals, horizontal and unit."""
        if "normal" not in self._cached:
            n = np.mean(np.asarray([d.normal for d in self.seen]), axis=0)
            n[2] = 0.0
            self._cached["normal"] = n / max(float(np.linalg.norm(n)), 1e-9)
        return self._cached["normal"]

    def width(self) -> tuple[float, float]:
        """The door's width and its spread (one standard deviation), metres: between its fused
        edges when both were seen, else the median of the detections' estimates."""
        if not self.measured:
            w = np.asarray([d.width_m for d in self.seen])
            return float(np.median(w)), float(np.std(w))
        left, right = self._edges("left"), self._edges("right")
        along = self.normal[[1, 0]] * (-1.0, 1.0)  # the unit direction along the wall
        lo, hi = left[:, :2] @ along, right[:, :2] @ along
        spread = math.sqrt(float(np.var(lo)) + float(np.var(hi)))
        return abs(float(np.median(lo) - np.median(hi))), spread

    @property
    def frames(self) -> list[int]:
        return [d.frame for d in self.seen]

    @property
    def frames_closed(self) -> int:
        """The frames whose detector called this door closed."""
        return len(set(self.frames))

    @property
    def closed(self) -> bool:
        """Seen shut in most of the frames it was in view in."""
        return self.frames_closed > 0.5 * max(self.frames_in_view, self.frames_closed)

    @property
    def hit_ratio(self) -> float:
        """The share of the frames it was in view in that saw it shut."""
        return self.frames_closed / max(self.frames_in_view, self.frames_closed, 1)

    @property
    def best_frame(self) -> int:
        """The frame with the largest share of the leaf in view (the first of equals)."""
        return max(self.seen, key=lambda d: d.share).frame

    def to_json(self, frame_id: str) -> dict[str, Any]:
        """The track as ``rbcdd doors --json`` lists it."""
        width, width_spread = self.width()
        heights = np.asarray([d.height_m for d in self.seen])
        stamps = [d.stamp_ns for d in self.seen]
        return {
            "id": self.id,
            "frame_id": frame_id,
            "position_m": [round(float(v), 4) for v in self.position],
            "normal": [round(float(v), 4) for v in self.normal],
            "width_m": round(width, 4),
            "width_spread_m": round(width_spread, 4),
            "height_m": round(float(np.median(heights)), 4),
            "height_spread_m": round(float(np.std(heights)), 4),
            "state": "closed" if self.closed else "not_closed",
            "frames_closed": self.frames_closed,
            "frames_in_view": max(self.frames_in_view, self.frames_closed),
            "first_stamp_ns": int(min(stamps)),
            "last_stamp_ns": int(max(stamps)),
            "best_frame": self.best_frame,
        }


@dataclass(frozen=True)
class FrameView:
    """What one frame could see: where its camera was, which directions its image spans, and
    how near its returns lie in each coarse cell of the image.

    Attributes
    ----------
    index, stamp_ns : the frame.
    T_fixed_camera : (4, 4) the camera's body frame in the fixed frame.
    azimuth, elevation : (min, max) of its returns' directions in the body frame, radians.
    nearest : (rows, cols) the nearest return's range in each cell of the image (NaN: none),
        over ``azimuth`` and ``elevation``, metres.
    """

    index: int
    stamp_ns: int
    T_fixed_camera: np.ndarray
    azimuth: tuple[float, float]
    elevation: tuple[float, float]
    nearest: np.ndarray

    def covers(self, point: np.ndarray, params: TrackParams) -> bool:
        """Whether ``point`` (fixed frame) lies in the view, within range, and is not hidden
        behind returns nearer than it by more than ``params.occlusion_m``."""
        T = self.T_fixed_camera
        p = T[:3, :3].T @ (np.asarray(point, dtype=np.float64) - T[:3, 3])
        rng = float(np.linalg.norm(p))
        if p[0] <= 0 or not 0.3 < rng <= params.max_range_m:
            return False
        az, el = math.atan2(p[1], p[0]), math.atan2(p[2], math.hypot(p[0], p[1]))
        (a0, a1), (e0, e1) = self.azimuth, self.elevation
        if not (a0 <= az <= a1 and e0 <= el <= e1):
            return False
        rows, cols = self.nearest.shape
        c = min(int((a1 - az) / max(a1 - a0, 1e-9) * cols), cols - 1)
        r = min(int((e1 - el) / max(e1 - e0, 1e-9) * rows), rows - 1)
        near = self.nearest[r, c]
        return not (math.isfinite(near) and near < rng - params.occlusion_m)


def frame_view(
    index: int, stamp_ns: int, T_fixed_camera: np.ndarray, points_body: np.ndarray
) -> FrameView | None:
    """The view of a frame from its points (body frame, metres); None without returns."""
    pts = points_body.reshape(-1, 3)
    pts = pts[:: max(1, len(pts) // VIEW_SAMPLES)].astype(np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 50:
        return None
    az = np.arctan2(pts[:, 1], pts[:, 0])
    el = np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1]))
    rng = np.linalg.norm(pts, axis=1)
    a0, a1 = float(az.min()), float(az.max())
    e0, e1 = float(el.min()), float(el.max())
    rows, cols = COARSE
    c = np.minimum(((a1 - az) / max(a1 - a0, 1e-9) * cols).astype(int), cols - 1)
    r = np.minimum(((e1 - el) / max(e1 - e0, 1e-9) * rows).astype(int), rows - 1)
    nearest = np.full(COARSE, np.inf)
    np.minimum.at(nearest, (r, c), rng)
    nearest[np.isinf(nearest)] = np.nan
    return FrameView(index, stamp_ns, np.asarray(T_fixed_camera), (a0, a1), (e0, e1), nearest)


def detections(report: Mapping[str, Any], T_fixed_source: np.ndarray) -> list[Detection]:
    """The doors of one frame's ``--json`` object, moved into the fixed frame by
    ``T_fixed_source`` (the pose of the frame its points are in)."""
    out = []
    R, t = T_fixed_source[:3, :3], T_fixed_source[:3, 3]
    for d in report.get("doors", []):
        c = R @ np.asarray(d["center_sensor"], dtype=np.float64) + t
        n = R @ np.asarray(d.get("normal_sensor", (0.0, 0.0, 0.0)), dtype=np.float64)
        n[2] = 0.0
        if float(np.linalg.norm(n)) < 1e-6:
            continue
        n /= np.linalg.norm(n)
        if float(n[:2] @ (t - c)[:2]) < 0:  # facing the camera that saw it
            n = -n
        clipped = d.get("clipped", {})
        seen = float(d["width_interval_m"][0] or 0.0)
        out.append(
            Detection(
                int(report.get("frame", 0)), int(report.get("stamp_ns", 0)), c, n,
                float(d["width_m"]), float(d["height_m"]),
                bool(clipped.get("left")), bool(clipped.get("right")),
                min(1.0, seen / max(float(d["width_m"]), 1e-6)),
            )
        )  # fmt: skip
    return out


class DoorMap:
    """Door tracks built frame by frame (:meth:`add`), finished with :meth:`finish`."""

    def __init__(self, frame_id: str, params: TrackParams | None = None) -> None:
        self.frame_id = frame_id
        self.params = params or TrackParams()
        self.tracks: list[DoorTrack] = []
        self.views: list[FrameView] = []

    def _matches(self, track: DoorTrack, d: Detection) -> float | None:
        """How far ``d`` is from ``track`` (along the wall, metres) when it belongs to it."""
        n = track.normal
        cos = max(-1.0, min(1.0, float(n @ d.normal)))
        if math.degrees(math.acos(cos)) > self.params.angle_deg:
            return None
        gap = d.centre - track.position
        across = abs(float(gap @ n))
        along = float(np.linalg.norm(gap[:2] - (gap @ n) * n[:2]))
        if across > self.params.across_m or along > self.params.along_m:
            return None
        return along

    def add(self, view: FrameView | None, found: list[Detection]) -> None:
        """One frame: its view (None when its pose or returns are unknown) and its doors."""
        if view is not None:
            self.views.append(view)
        taken: set[int] = set()
        for d in found:
            scored = [
                (score, t.id)
                for t in self.tracks
                if t.id not in taken and (score := self._matches(t, d)) is not None
            ]
            if scored:
                track = self.tracks[min(scored)[1]]
            else:
                track = DoorTrack(len(self.tracks))
                self.tracks.append(track)
            taken.add(track.id)
            track.add(d)

    def finish(self) -> list[DoorTrack]:
        """Count each track's frames in view over every frame, and return the tracks."""
        for track in self.tracks:
            position = track.position
            covering = {v.index for v in self.views if v.covers(position, self.params)}
            track.frames_in_view = len(covering | set(track.frames))
        return self.tracks

    def to_json(self) -> dict[str, Any]:
        """``{"frame_id": ..., "doors": [...]}`` (``rbcdd doors --json``)."""
        return {
            "frame_id": self.frame_id,
            "doors": [t.to_json(self.frame_id) for t in self.finish()],
        }


def _wrap90(deg: float) -> float:
    """An angle of the walls (which repeat every 90°) reduced to [-45, 45)."""
    return (deg + 45.0) % 90.0 - 45.0


@dataclass
class HeadingPrior:
    """The walls' orientation in the fixed frame, carried to each frame by the camera's yaw.

    In a fixed frame (``odom`` or ``map``) the building's walls keep one orientation, up to
    multiples of 90°: a frame whose heading the detector confirmed on a wall of its own
    (:meth:`observe`: estimated from its dominant wall, or a given heading refined on one)
    says what it is, as its heading minus the camera's yaw. :meth:`prior` gives a frame the
    heading that orientation implies at its yaw, once ``agree`` of the last ``window``
    observations agree on it within ``tolerance_deg`` (one frame misled by, say, a half-open
    leaf cannot set it), and the mean of those that agree; before then it gives None and the
    frame's heading is estimated from its scan. Odometry's slow drift in yaw moves the
    orientation it sees; the window follows it.
    """

    window: int = 15
    agree: int = 3
    tolerance_deg: float = 3.0
    offsets: list[float] = field(default_factory=list)

    def observe(self, heading_deg: float, yaw_deg: float) -> None:
        """A frame whose heading ``heading_deg`` was confirmed on its walls, at camera yaw
        ``yaw_deg`` in the fixed frame."""
        self.offsets.append(_wrap90(heading_deg - yaw_deg))
        del self.offsets[: -self.window]

    def orientation(self) -> float | None:
        """The walls' orientation in the fixed frame (degrees, within ±45), or None while
        fewer than ``agree`` observations agree."""
        best: list[float] = []
        for o in self.offsets:
            near = [
                o + _wrap90(p - o)
                for p in self.offsets
                if abs(_wrap90(p - o)) <= self.tolerance_deg
            ]
            if len(near) > len(best):
                best = near
        if len(best) < self.agree:
            return None
        return _wrap90(float(np.mean(best)))

    def prior(self, yaw_deg: float) -> float | None:
        """The heading for a frame at camera yaw ``yaw_deg``, or None (estimate it)."""
        walls = self.orientation()
        return None if walls is None else _wrap90(walls + yaw_deg)


def confirmed(report: Mapping[str, Any]) -> bool:
    """Whether a frame's heading was found on a wall of its own scan: estimated from its walls,
    or given and refined on one (``heading_choice`` "refined" or "estimated", not "given"),
    and not the 0° of a scan without vertical planes."""
    choice = report.get("heading_choice")
    if choice is not None:
        if choice == "given":
            return False
        return "no vertical planes" not in str(report.get("heading_reason", ""))
    if report.get("heading_source") == "estimated":  # reports without heading_choice
        return not any("no vertical planes" in n for n in report.get("notes", ()))
    return float(report.get("heading_refinement_deg") or 0.0) != 0.0
