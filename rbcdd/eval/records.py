"""Per-scan records: one scan's verdict scored against its ground truth.

An :class:`EvalRecord` is small, picklable and JSON-able, so it is what workers send back
instead of clouds; for a wrong verdict it names the rule that decided it (:class:`DecidingRule`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rbcdd.errors import RbcddError

if TYPE_CHECKING:
    from rbcdd.pipeline import PipelineResult

from rbcdd.eval.dataset import EvalTask, Truth
from rbcdd.regions import BANDS, REGIONS


@dataclass(frozen=True)
class DecidingRule:
    """Why a verdict was wrong: the rule (or the plane) that decided it.

    Attributes
    ----------
    kind : "missed" (a closed door called no door) or "false_alarm".
    plane_id : for a miss, the candidate nearest the true door centre (None when there was no
        candidate); for a false alarm, the plane that passed every rule.
    rule : the number (1-4) of the first failing check, None for a false alarm or no candidate.
    check : the failing check's name ("parallel", "between_walls", "recess", "width",
        "height"), "no candidate", or "passed all rules".
    detail : the check's own explanation (measured values).
    distance_m : distance from that plane's door centre to the true door centre, metres
        (None when either is unknown).
    """

    kind: str
    plane_id: int | None
    rule: int | None
    check: str
    detail: str
    distance_m: float | None = None

    def describe(self) -> str:
        """One line, e.g. ``missed: rule 4 (width) of plane 3: measured 0.62 m``."""
        if self.kind == "missed" and self.plane_id is None:
            return (
                f"missed: no candidate ({self.detail})" if self.detail else "missed: no candidate"
            )
        near = f", {self.distance_m:.2f} m from the door" if self.distance_m is not None else ""
        if self.kind == "missed":
            rule = f"rule {self.rule} ({self.check})"
            return f"missed: {rule} of plane {self.plane_id}{near}: {self.detail}"
        return f"false alarm: plane {self.plane_id} passed all rules: {self.detail}"

    def to_json(self) -> dict[str, Any]:
        """Plain dict of the fields."""
        return {
            "kind": self.kind,
            "plane_id": self.plane_id,
            "rule": self.rule,
            "check": self.check,
            "detail": self.detail,
            "distance_m": round_or_none(self.distance_m),
        }


@dataclass(frozen=True)
class EvalRecord:
    """The outcome of one scan under one parameter set: small, picklable, JSON-able.

    Attributes
    ----------
    task_id, name, file : which scan (``file`` is None for a simulated sample).
    truth : the ground truth, or None when it could not be read.
    predicted_closed : the verdict, or None when the scan failed.
    predicted_center_sensor : (3,) centre of the first detected door, scan's own frame, metres.
    predicted_width_m, predicted_height_m : its size, metres.
    center_error_m : Euclidean distance between predicted and true centres (true positives
        with a known centre only), metres.
    width_error_m, height_error_m : predicted minus true size (true positives), metres.
    decided_by : for a wrong verdict, the rule that decided it.
    reason : the pipeline's one-sentence reason.
    n_planes : planes the pipeline found.
    heading_deg, heading_source : the heading used and where it came from.
    heading_choice : what the alignment decided about it ("given", "refined", "estimated").
    timings_ms : ``load`` (read or simulate) and each pipeline stage, plus ``total``.
    error : why the scan failed (it could not be loaded, or a stage failed), else None.
    """

    task_id: int
    name: str
    file: str | None
    truth: Truth | None
    predicted_closed: bool | None = None
    predicted_center_sensor: tuple[float, float, float] | None = None
    predicted_width_m: float | None = None
    predicted_height_m: float | None = None
    center_error_m: float | None = None
    width_error_m: float | None = None
    height_error_m: float | None = None
    decided_by: DecidingRule | None = None
    reason: str | None = None
    n_planes: int | None = None
    heading_deg: float | None = None
    heading_source: str | None = None
    heading_choice: str | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    error: str | None = None

    @property
    def failed(self) -> bool:
        """True when there is no verdict to score."""
        return self.error is not None or self.predicted_closed is None or self.truth is None

    @property
    def outcome(self) -> str:
        """ "tp", "fn", "fp", "tn" or "failed"."""
        if self.failed:
            return "failed"
        assert self.truth is not None
        if self.truth.closed:
            return "tp" if self.predicted_closed else "fn"
        return "fp" if self.predicted_closed else "tn"

    @property
    def correct(self) -> bool:
        """True for a true positive or a true negative."""
        return self.outcome in ("tp", "tn")

    def to_json(self) -> dict[str, Any]:
        """The record as one flat JSON object (see :meth:`EvalReport.to_json`)."""
        t = self.truth
        return {
            "task_id": self.task_id,
            "name": self.name,
            "file": self.file,
            "outcome": self.outcome,
            "label": t.label if t else None,
            "closed_door": t.closed if t else None,
            "predicted_closed_door": self.predicted_closed,
            "region": t.region if t else None,
            "band": t.band if t else None,
            "distance_m": round_or_none(t.distance_m) if t else None,
            "angle_deg": round_or_none(t.angle_deg) if t else None,
            "door_center_sensor": _vec(t.door_center_sensor) if t else None,
            "door_width_m": round_or_none(t.door_width_m) if t else None,
            "door_height_m": round_or_none(t.door_height_m) if t else None,
            "leaf_seen_width_m": round_or_none(t.leaf_seen_m) if t else None,
            "leaf_seen_height_m": round_or_none(t.leaf_seen_height_m) if t else None,
            "sensor_height_m": round_or_none(t.sensor_height_m) if t else None,
            "heading_error_deg": round_or_none(t.heading_error_deg) if t else None,
            "niche_width_m": round_or_none(t.niche_width_m) if t else None,
            "niche_height_m": round_or_none(t.niche_height_m) if t else None,
            "niche_shelves": t.niche_shelves if t else None,
            "predicted_center_sensor": _vec(self.predicted_center_sensor),
            "predicted_width_m": round_or_none(self.predicted_width_m),
            "predicted_height_m": round_or_none(self.predicted_height_m),
            "center_error_m": round_or_none(self.center_error_m),
            "width_error_m": round_or_none(self.width_error_m),
            "height_error_m": round_or_none(self.height_error_m),
            "decided_by": self.decided_by.to_json() if self.decided_by else None,
            "reason": self.reason,
            "n_planes": self.n_planes,
            "heading_deg": round_or_none(self.heading_deg),
            "heading_source": self.heading_source,
            "heading_choice": self.heading_choice,
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "error": self.error,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> EvalRecord:
        """Rebuild a record from :meth:`to_json` output (values as rounded there).

        Every field is checked for its type (a report may come from anywhere: the debugger
        reads uploaded ones), and a region or band must be one of :mod:`rbcdd.regions`'.

        Raises
        ------
        ValueError : a field of the wrong type or value, naming it.
        """
        if not isinstance(d, Mapping):
            raise ValueError("a record must be an object")
        truth = None
        if d.get("closed_door") is not None:
            truth = Truth(
                label=_text(d, "label"),
                closed=_flag(d, "closed_door"),
                door_center_sensor=_tvec(_vector(d, "door_center_sensor")),
                door_width_m=_number(d, "door_width_m"),
                door_height_m=_number(d, "door_height_m"),
                region=_choice(d, "region", REGIONS),
                band=_choice(d, "band", BANDS),
                distance_m=_number(d, "distance_m"),
                angle_deg=_number(d, "angle_deg"),
                leaf_seen_m=_number(d, "leaf_seen_width_m"),
                leaf_seen_height_m=_number(d, "leaf_seen_height_m"),
                sensor_height_m=_number(d, "sensor_height_m"),
                heading_error_deg=_number(d, "heading_error_deg"),
                niche_width_m=_number(d, "niche_width_m"),
                niche_height_m=_number(d, "niche_height_m"),
                niche_shelves=_count(d, "niche_shelves"),
            )
        dec = d.get("decided_by")
        if dec is not None and not isinstance(dec, Mapping):
            raise ValueError("decided_by must be an object")
        task_id = d.get("task_id")
        if isinstance(task_id, bool) or not isinstance(task_id, int):
            raise ValueError(f"task_id must be a whole number; got {str(task_id)[:40]!r}")
        name = _text(d, "name")
        if name is None:
            raise ValueError("name must be a string")
        timings = d.get("timings_ms") or {}
        if not isinstance(timings, Mapping) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in timings.values()
        ):
            raise ValueError("timings_ms must map stages to numbers")
        return cls(
            task_id=task_id,
            name=name,
            file=_text(d, "file"),
            truth=truth,
            predicted_closed=_flag(d, "predicted_closed_door", optional=True),
            predicted_center_sensor=_tvec(_vector(d, "predicted_center_sensor")),
            predicted_width_m=_number(d, "predicted_width_m"),
            predicted_height_m=_number(d, "predicted_height_m"),
            center_error_m=_number(d, "center_error_m"),
            width_error_m=_number(d, "width_error_m"),
            height_error_m=_number(d, "height_error_m"),
            decided_by=None if not dec else _deciding_rule(dec),
            reason=_text(d, "reason"),
            n_planes=None if d.get("n_planes") is None else int(_number(d, "n_planes") or 0),
            heading_deg=_number(d, "heading_deg"),
            heading_source=_text(d, "heading_source"),
            heading_choice=_text(d, "heading_choice"),
            timings_ms={str(k): float(v) for k, v in timings.items()},
            error=_text(d, "error"),
        )


def _text(d: Mapping[str, Any], key: str) -> str | None:
    v = d.get(key)
    if v is not None and not isinstance(v, str):
        raise ValueError(f"{key} must be a string; got {type(v).__name__}")
    return v


def _flag(d: Mapping[str, Any], key: str, optional: bool = False) -> Any:
    v = d.get(key)
    if not (isinstance(v, bool) or (optional and v is None)):
        raise ValueError(f"{key} must be true or false; got {str(v)[:40]!r}")
    return v


def _number(d: Mapping[str, Any], key: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{key} must be a finite number; got {str(v)[:40]!r}")
    return float(v)


def _count(d: Mapping[str, Any], key: str) -> int | None:
    v = d.get(key)
    if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
        raise ValueError(f"{key} must be a whole number; got {str(v)[:40]!r}")
    return v


def _vector(d: Mapping[str, Any], key: str) -> list[float] | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{key} must be [x, y, z]")
    return [float(_number({key: x}, key) or 0.0) for x in v]


def _choice(d: Mapping[str, Any], key: str, allowed: tuple[str, ...]) -> str | None:
    v = d.get(key)
    if v is not None and v not in allowed:
        raise ValueError(f"{key} must be one of {', '.join(allowed)}; got {str(v)[:40]!r}")
    return v


def _deciding_rule(d: Mapping[str, Any]) -> DecidingRule:
    kind, check, detail = _text(d, "kind"), _text(d, "check"), _text(d, "detail")
    rule = d.get("rule")
    if rule is not None and (isinstance(rule, bool) or not isinstance(rule, int)):
        raise ValueError("decided_by.rule must be a whole number")
    plane = d.get("plane_id")
    if plane is not None and (isinstance(plane, bool) or not isinstance(plane, int)):
        raise ValueError("decided_by.plane_id must be a whole number")
    return DecidingRule(
        kind or "", plane, rule, check or "", detail or "", _number(d, "distance_m")
    )


def round_or_none(v: float | None, nd: int = 6) -> float | None:
    return None if v is None else round(float(v), nd)


def _vec(v: Sequence[float] | None) -> list[float] | None:
    return None if v is None else [round(float(x), 6) for x in v]


def _tvec(v: Sequence[float] | None) -> tuple[float, float, float] | None:
    return None if v is None else (float(v[0]), float(v[1]), float(v[2]))


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return float(np.linalg.norm(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))


def record_from_result(
    result: PipelineResult,
    truth: Truth,
    *,
    task_id: int = 0,
    name: str | None = None,
    file: str | None = None,
    load_ms: float | None = None,
) -> EvalRecord:
    """Score one pipeline run against its ground truth.

    Parameters
    ----------
    result : the run (:func:`rbcdd.pipeline.detect`).
    truth : the scan's ground truth.
    task_id, name, file : identify the scan in the report (``name`` defaults to the scan's).
    load_ms : time spent reading or simulating the scan, milliseconds.

    Returns
    -------
    EvalRecord
    """
    from rbcdd.pipeline import aligned_to_source

    d = result.decision
    closed = bool(d.closed_door)
    center = width = height = None
    if d.doors:
        door = d.doors[0]
        c = aligned_to_source(result, door.center_aligned)
        center = (float(c[0]), float(c[1]), float(c[2]))
        width, height = float(door.width_m), float(door.height_m)
    c_err = w_err = h_err = None
    if closed and truth.closed:
        if center is not None and truth.door_center_sensor is not None:
            c_err = _dist(center, truth.door_center_sensor)
        if width is not None and truth.door_width_m is not None:
            w_err = width - truth.door_width_m
        if height is not None and truth.door_height_m is not None:
            h_err = height - truth.door_height_m
    decided = None
    if truth.closed and not closed:
        decided = _blame_miss(result, truth)
    elif closed and not truth.closed:
        door = d.doors[0]
        decided = DecidingRule(
            "false_alarm",
            door.plane_id,
            None,
            "passed all rules",
            f"{door.width_m:.2f} m x {door.height_m:.2f} m at "
            f"({', '.join(f'{v:+.2f}' for v in center or ())}) m",
        )
    timings = {"load": float(load_ms)} if load_ms is not None else {}
    timings.update({k: float(v) for k, v in result.timings_ms.items()})
    scan = result.scan
    return EvalRecord(
        task_id=task_id,
        name=name if name is not None else scan.name,
        file=file,
        truth=truth,
        predicted_closed=closed,
        predicted_center_sensor=center,
        predicted_width_m=width,
        predicted_height_m=height,
        center_error_m=c_err,
        width_error_m=w_err,
        height_error_m=h_err,
        decided_by=decided,
        reason=d.reason,
        n_planes=len(result.planes.planes),
        heading_deg=float(result.align.heading_deg),
        heading_source=result.align.heading_source,
        heading_choice=getattr(result.align, "heading_choice", None),
        timings_ms=timings,
    )


def _blame_miss(result: PipelineResult, truth: Truth) -> DecidingRule:
    """The first failing check of the candidate nearest the true door (or the best one)."""
    from rbcdd.pipeline import aligned_to_source

    cands = result.decision.candidates
    if not cands:
        return DecidingRule("missed", None, None, "no candidate", result.decision.reason)
    best, dist = cands[0], None
    if truth.door_center_sensor is not None:
        centres = aligned_to_source(result, np.stack([c.center_aligned for c in cands]))
        gaps = np.linalg.norm(centres - np.asarray(truth.door_center_sensor), axis=1)
        i = int(np.argmin(gaps))
        best, dist = cands[i], float(gaps[i])
    fail = best.first_failure()
    assert fail is not None  # the scan was called no door, so no candidate passed every rule
    detail = fail.detail or (f"{fail.value:.3f} {fail.unit}" if fail.value is not None else "")
    return DecidingRule("missed", best.plane_id, fail.rule, fail.name, detail, dist)


def failed_record(
    task: EvalTask, message: str, truth: Truth | None = None, load_ms: float | None = None
) -> EvalRecord:
    return EvalRecord(
        task_id=task.task_id,
        name=task.name,
        file=task.path,
        truth=truth,
        error=message,
        timings_ms={} if load_ms is None else {"load": load_ms},
    )


def error_message(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, RbcddError) else f"{type(exc).__name__}: {exc}"
