"""The detector over a robot log with its poses: each frame's doors fused into door tracks in a
fixed frame (:mod:`rbcdd.doormap`), the heading carried from frame to frame by odometry.

:func:`run_doors` streams a log's frames, gives each the heading an earlier frame settled,
turned by the camera's change of yaw since (:class:`rbcdd.doormap.HeadingPrior`; the detector
takes it as a prior and checks it against the scan's own walls), runs the detector (here, or on
worker processes, at most ``2 x workers`` frames in flight), and adds each frame's view and
doors to a :class:`rbcdd.doormap.DoorMap`.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from rbcdd.doormap import DoorMap, HeadingPrior, TrackParams, confirmed, detections, frame_view
from rbcdd.io.logs import FrameQuery, LogDamaged, LogError, LogFrame, RobotLog
from rbcdd.params import Params
from rbcdd.stream import FrameResult, frame_report

FIXED_FRAMES = ("map", "odom")
"""The fixed frames door tracks are built in, the first the log has by default."""

PRIOR_LAG = 8
"""A frame's carried heading comes from the frames at least this many before it: the same
whatever the number of workers (at most this many frames are in flight)."""

PRIOR_SOURCE = "odometry"
"""``heading_source`` of a frame whose heading was carried by odometry."""


def fixed_frame(log: RobotLog, wanted: str | None) -> str:
    """The fixed frame to build tracks in: ``wanted`` (checked), else ``map`` when the log's
    transforms have it, else ``odom``.

    Raises
    ------
    LogError : the log has neither, or not the one asked for.
    """
    frames = log.transforms().frames()
    if wanted is not None:
        if wanted not in frames:
            have = ", ".join(sorted(frames)) or "none"
            raise LogError(f"the log's transforms have no frame {wanted!r} (they have: {have})")
        return wanted
    found = next((f for f in FIXED_FRAMES if f in frames), None)
    if found is None:
        raise LogError(
            "door tracks need the robot's poses: the log's transforms have neither map nor odom"
        )
    return found


@dataclass(frozen=True)
class PosedFrame:
    """A frame with its camera's pose in the fixed frame (None where the transforms do not
    reach its stamp)."""

    frame: LogFrame
    T_fixed_source: np.ndarray | None
    T_fixed_body: np.ndarray | None
    yaw_deg: float | None
    """The camera's yaw in the odometry frame (``odom`` when the log has it), degrees."""


def posed_frames(
    log: RobotLog, query: FrameQuery, fixed: str, odometry: str | None = None
) -> Iterator[PosedFrame]:
    """The log's frames with their poses in ``fixed``, and the camera's yaw in ``odometry``
    (``fixed`` when None)."""
    from rbcdd.io.tf import body_pose, yaw_deg

    tf = log.transforms()
    tol = int(query.tf_tolerance_ms * 1e6)
    for frame in log.frames(query):
        try:
            T = tf.lookup(fixed, frame.frame_id, frame.stamp_ns, tol)
            T_odom = (
                T
                if odometry in (None, fixed)
                else tf.lookup(odometry, frame.frame_id, frame.stamp_ns, tol)
            )
        except LookupError:
            yield PosedFrame(frame, None, None, None)
            continue
        # the points are in frame_id's coordinates; the scan's body frame is that frame turned
        # to x forward when it was read as optical
        optical = frame.scan.source_frame == "optical" if frame.scan is not None else False
        T_body = body_pose(T) if optical else T
        R_odom = (body_pose(T_odom) if optical else T_odom)[:3, :3]
        yield PosedFrame(frame, T, T_body, yaw_deg(R_odom))


def _with_prior(posed: PosedFrame, prior: HeadingPrior) -> LogFrame:
    """The frame with the carried heading as its given heading (when there is one)."""
    frame = posed.frame
    if frame.scan is None or posed.yaw_deg is None or frame.scan.heading_deg is not None:
        return frame
    heading = prior.prior(posed.yaw_deg)
    if heading is None:
        return frame
    scan = dataclasses.replace(frame.scan, heading_deg=heading, heading_source=PRIOR_SOURCE)
    note = f"heading {heading:.1f}° carried by odometry from an earlier frame"
    return dataclasses.replace(frame, scan=scan, notes=(*frame.notes, note))


@dataclass
class DoorRun:
    """What :func:`run_doors` gives: the finished map, every frame's result (reports without
    their points), and the error that cut the log short (None when it was read to its end)."""

    door_map: DoorMap
    results: list[FrameResult]
    damage: LogDamaged | None = None


def run_doors(
    log: RobotLog,
    query: FrameQuery,
    params: Params,
    *,
    fixed: str | None = None,
    track_params: TrackParams | None = None,
    workers: int = 1,
    carry_heading: bool = True,
    progress: Callable[[int, int], None] | None = None,
    on_frame: Callable[[FrameResult], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> DoorRun:
    """Run the detector over ``log`` and fuse its doors into tracks in a fixed frame.

    Parameters
    ----------
    log, query : the log and which frames of which topic.
    params : the pipeline's parameters.
    fixed : the fixed frame; None takes :func:`fixed_frame`'s choice.
    track_params : how detections are associated.
    workers : processes for the pipeline (1: here).
    carry_heading : give each frame the heading carried by odometry (else each frame's
        heading is estimated from its scan, or taken from ``query.heading_frame``).
    progress : ``progress(done, total)`` as frames finish.
    on_frame : called with each frame's result, in order, as it finishes.
    stop : asked before each frame; when it returns True no further frame is started (the
        map holds the frames before).

    Raises
    ------
    LogError : the log has no fixed frame, or no usable depth topic.
    """
    frame_id = fixed_frame(log, fixed)
    run = DoorRun(DoorMap(frame_id, track_params), [])
    prior = HeadingPrior()
    topic = log.depth_topic(query.topic)
    query = dataclasses.replace(query, topic=topic)
    total = log.frame_count(topic)
    file = str(log.path)

    observed: collections.deque[tuple[int, float, float]] = collections.deque()

    def settle(posed: PosedFrame, frame: LogFrame, outcome: tuple[Any, str | None]) -> None:
        report, error = outcome
        if report is not None and posed.yaw_deg is not None and confirmed(report):
            observed.append((len(run.results), float(report["heading_deg"]), posed.yaw_deg))
        result = FrameResult(dataclasses.replace(frame, scan=None), report, error)
        run.results.append(result)
        if on_frame is not None:
            on_frame(result)
        if report is not None and posed.T_fixed_source is not None:
            run.door_map.add(None, detections(report, posed.T_fixed_source))
        if progress is not None:
            progress(min(len(run.results) * query.every, total), total)

    def prepared(posed: PosedFrame, seq: int) -> LogFrame:
        while observed and observed[0][0] < seq - PRIOR_LAG:
            prior.observe(*observed.popleft()[1:])
        scan = posed.frame.scan
        if scan is not None and posed.T_fixed_body is not None:
            v = frame_view(posed.frame.index, posed.frame.stamp_ns, posed.T_fixed_body, scan.points)
            if v is not None:
                run.door_map.views.append(v)
        return _with_prior(posed, prior) if carry_heading else posed.frame

    odometry = "odom" if "odom" in log.transforms().frames() else frame_id
    frames = _until(posed_frames(log, query, frame_id, odometry), stop)
    try:
        if workers <= 1:
            for seq, posed in enumerate(frames):
                frame = prepared(posed, seq)
                settle(posed, frame, frame_report(frame, params, file))
        else:
            _run_pool(frames, prepared, settle, params, file, workers)
    except LogDamaged as exc:
        run.damage = exc
    run.door_map.finish()
    return run


def _until(frames: Iterator[PosedFrame], stop: Callable[[], bool] | None) -> Iterator[PosedFrame]:
    for posed in frames:
        if stop is not None and stop():
            return
        yield posed


def _run_pool(
    frames: Iterator[PosedFrame],
    prepared: Callable[[PosedFrame, int], LogFrame],
    settle: Callable[[PosedFrame, LogFrame, tuple[Any, str | None]], None],
    params: Params,
    file: str,
    workers: int,
) -> None:
    """The frames on ``workers`` processes, at most ``2 x workers`` (and :data:`PRIOR_LAG`) in
    flight, settled in order (those in flight when the log breaks off are settled before the
    error goes on)."""
    from rbcdd.parallel import ordered_map

    def jobs() -> Iterator[tuple[tuple[PosedFrame, LogFrame], tuple[Any, ...]]]:
        for seq, posed in enumerate(frames):
            frame = prepared(posed, seq)
            yield (posed, frame), (frame, params, file)

    in_flight = min(2 * workers - 1, PRIOR_LAG)
    for (posed, frame), outcome in ordered_map(frame_report, jobs(), workers, in_flight):
        settle(posed, frame, outcome)
