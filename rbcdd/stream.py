"""The detector over a stream of frames (a robot log), in order, on one process or several.

:func:`detect_frames` takes the frames a log yields (:class:`rbcdd.io.logs.LogFrame`) and gives
back, in the same order, each with its ``rbcdd detect --json`` object (and the log's keys:
``frame``, ``stamp_ns``, ``topic``) or its error. Frames read with ``decode=False`` are decoded
where they are detected: with several workers the messages are read here and each worker
decodes and detects its frames, a large frame's data reaching it through shared memory
(:class:`rbcdd.parallel.SharedSlots`), so the reading process is not what limits the rate. At
most ``2 x workers`` frames are in flight, so the memory stays that of a few frames whatever the
log's length.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from rbcdd.errors import RbcddError
from rbcdd.io.logs import LogFrame
from rbcdd.params import Params


@dataclass(frozen=True)
class FrameResult:
    """One frame and what the detector made of it.

    Attributes
    ----------
    frame : the frame as read (its scan is dropped once detected, to keep memory flat).
    report : the ``--json`` object with ``frame``, ``stamp_ns`` and ``topic``; None on error.
    error : why the frame has no verdict (it could not be decoded, or a stage failed).
    """

    frame: LogFrame
    report: dict[str, Any] | None
    error: str | None = None


def frame_report(
    frame: LogFrame, params: Params, file: str
) -> tuple[dict[str, Any] | None, str | None]:
    """The ``--json`` object of one frame (decoded here when its decoding is pending), or its
    error."""
    from rbcdd.pipeline import detect, to_json

    frame = frame.decoded()
    if frame.scan is None:
        return None, frame.error or "no scan"
    try:
        report = to_json(detect(frame.scan, params), file)
    except RbcddError as exc:
        return None, str(exc)
    report["notes"] = [*frame.notes, *report["notes"]]
    report.update(frame=frame.index, stamp_ns=frame.stamp_ns, topic=frame.topic)
    return report, None


def _light(frame: LogFrame) -> LogFrame:
    """The frame without its points or message (what is kept)."""
    from dataclasses import replace

    return replace(frame, scan=None, pending=None)


def detect_frames(
    frames: Iterable[LogFrame], params: Params, file: str, workers: int = 1
) -> Iterator[FrameResult]:
    """Each frame's verdict, in the frames' order.

    Parameters
    ----------
    frames : what :meth:`rbcdd.io.logs.RobotLog.frames` yields (``decode=False`` leaves the
        decoding to the workers).
    params : the pipeline's parameters.
    file : what the reports' ``file`` key says (the log's path).
    workers : 1 runs here; more runs the pipeline in that many local processes.
    """
    if workers <= 1:
        for frame in frames:
            report, error = frame_report(frame, params, file)
            yield FrameResult(_light(frame), report, error)
        return
    from rbcdd.parallel import SharedSlots, ordered_map

    in_flight = 2 * workers - 1
    slots = SharedSlots(in_flight + 1)  # one per frame a worker may still be reading
    try:
        jobs = ((_light(f), (_sharing(f, slots), params, file)) for f in frames)
        for done, outcome in ordered_map(_shared_report, jobs, workers, in_flight):
            yield FrameResult(done, *outcome)
    finally:
        slots.close()


def _sharing(frame: LogFrame, slots: Any) -> LogFrame:
    """``frame`` with its pending message's data in shared memory (``slots``) when it is
    large: pickling a 640 x 480 cloud's 5 MB through the pool's pipe costs both ends more than
    the detector can spare."""
    from dataclasses import replace

    from rbcdd.io.bag import MessageScan
    from rbcdd.parallel import SHARED_MIN_BYTES

    make = frame.pending
    if not isinstance(make, MessageScan):
        return frame
    data = getattr(make.msg, "data", None)
    if not isinstance(data, np.ndarray) or data.nbytes < SHARED_MIN_BYTES:
        return frame
    msg = SimpleNamespace(**{**vars(make.msg), "data": slots.put(data)})
    return replace(frame, pending=replace(make, msg=msg))


def _shared_report(
    frame: LogFrame, params: Params, file: str
) -> tuple[dict[str, Any] | None, str | None]:
    """:func:`frame_report` in a worker, reading the message's data where :func:`_sharing`
    put it."""
    from dataclasses import replace

    from rbcdd.io.bag import MessageScan
    from rbcdd.parallel import SharedArray

    make = frame.pending
    if isinstance(make, MessageScan) and isinstance(getattr(make.msg, "data", None), SharedArray):
        msg = SimpleNamespace(**{**vars(make.msg), "data": make.msg.data.array()})
        frame = replace(frame, pending=replace(make, msg=msg))
    return frame_report(frame, params, file)
