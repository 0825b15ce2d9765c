"""Evaluation at scale: datasets, per-scan records, metrics, executors and sweeps.

A dataset is a list of :class:`EvalTask`: a scan file with a ground-truth sidecar
(CONVENTIONS.md, "Sidecar JSON"), or a :class:`rbcdd.synth.Sample` that the worker simulates on
the fly (so the 640x480 protocol never has to be written to disk). A worker loads or simulates
the scan, runs :func:`rbcdd.pipeline.detect` and returns a small :class:`EvalRecord` per
parameter set; whole clouds never travel between processes.

:func:`evaluate` runs the tasks serially, on local processes (``workers > 1``) or on an
existing Dask cluster (``dask_address``), and returns an :class:`EvalReport`: the method's
Table 2 (detection rate by angle region and distance band), false-positive rates by negative
state, accuracy, precision, recall, centre and size errors, per-stage timings and every wrong
verdict with the rule that decided it. The pipeline is deterministic (RANSAC is seeded), so
the records are the same whichever executor ran them; only the timings differ.

:func:`sweep` evaluates every combination of a parameter grid, re-using each scan's cached
stages across combinations (only the stages from the first changed section are recomputed).

This module prints nothing: progress goes through a ``progress(done, total)`` callback, and
:func:`format_report` and :func:`format_sweep` return text.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rbcdd.errors import ParamError, RbcddError, ScanError
from rbcdd.params import STAGE_PARAMS, Params

if TYPE_CHECKING:
    from rbcdd.pipeline import PipelineResult
    from rbcdd.scan import Scan
    from rbcdd.synth import Sample

REGIONS = ("0-30", "30-60", "60-120", "120-150", "150-180")
"""Angle regions of the method's Tables 1 and 2, degrees from the wall line."""

BANDS = ("1.5-2", "2-2.5", "2.5-3", "3-3.5")
"""Distance bands of the method's Tables 1 and 2, metres from the door centre."""

NEGATIVE_STATES = ("open", "half_open", "wall", "niche", "none")
"""Labels without a closed door, in the order the false-positive table lists them."""

TIMING_ORDER = ("load", "align", "normals", "segment", "planes", "extents", "rules", "total")
"""Timing keys in report order: ``load`` is reading the file or simulating the sample."""

REPORT_FORMAT = "rbcdd-eval/1"
"""Value of the ``format`` key of :meth:`EvalReport.to_json`."""

DASK_CONNECT_TIMEOUT_S = 10.0
"""How long :func:`run_tasks` waits for a Dask scheduler before giving up, seconds."""

LEAF_SEEN_EDGES_M = (0.0, 0.1, 0.2, 0.35, 0.5, 0.7)
"""Bins of the closed-door detection by how much of the leaf's width came back (the last one
open above), metres: a simulated scan's ``leaf_seen_width_m``."""

LEAF_SEEN_MIN_M = 0.2
"""The report's second Table 2 counts only closed doors with at least this much leaf in view."""

_REGION_UPPER_DEG = (30.0, 60.0, 120.0, 150.0)
_BAND_UPPER_M = (2.0, 2.5, 3.0)
_EPS = 1e-9

Progress = Callable[[int, int], None]
"""``progress(done, total)``, called as scans finish (``done`` counts scans, 1-based)."""


# --------------------------------------------------------------------------------------------
# Tasks and ground truth


@dataclass(frozen=True)
class EvalTask:
    """One scan to evaluate: a file (with its sidecar) or a sample to simulate.

    Attributes
    ----------
    task_id : position in the dataset; results are sorted by it.
    path : the scan file, or None for a sample.
    sample : the :class:`rbcdd.synth.Sample` to simulate, or None for a file.
    """

    task_id: int
    path: str | None = None
    sample: Sample | None = None

    def __post_init__(self) -> None:
        if (self.path is None) == (self.sample is None):
            raise ValueError("an EvalTask has exactly one of path and sample")

    @property
    def name(self) -> str:
        """File stem (``office1``) or sample name (``closed_00012``)."""
        if self.sample is not None:
            return str(self.sample.name)
        return Path(str(self.path)).stem


def scan_files(paths: Iterable[str | Path]) -> list[Path]:
    """The scan files of a dataset: each file as given, the scan files in each folder (sorted).

    Raises
    ------
    ScanError : a path does not exist, or a folder holds no scan file.
    """
    from rbcdd.scan import SCAN_SUFFIXES

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.suffix.lower() in SCAN_SUFFIXES and q.is_file()
            )
            if not found:
                raise ScanError(f"{p}: no scan files ({' '.join(SCAN_SUFFIXES)}) in this folder")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise ScanError(f"{p}: no such file or folder")
    return out


def file_tasks(paths: Iterable[str | Path]) -> list[EvalTask]:
    """Tasks for scan files, numbered in the order given."""
    return [EvalTask(i, path=str(p)) for i, p in enumerate(paths)]


def sample_tasks(samples: Iterable[Sample]) -> list[EvalTask]:
    """Tasks for simulated samples, numbered in the order given."""
    return [EvalTask(i, sample=s) for i, s in enumerate(samples)]


def spread_subset(n: int, limit: int | None) -> list[int]:
    """Indices of at most ``limit`` items of ``n``, evenly spread and in order.

    Raises
    ------
    ParamError : ``limit`` is not a positive whole number.
    """
    if limit is None or limit >= n:
        return list(range(n))
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ParamError(f"limit must be a positive whole number; got {limit!r}")
    return sorted({round(i * (n - 1) / max(1, limit - 1)) for i in range(limit)})


def protocol_subset(
    states: Sequence[str],
    seed: int = 0,
    heading_error_deg: float = 0.0,
    noise: str = "kinect",
    limit: int | None = None,
    per_negative: int | None = None,
) -> list[Sample]:
    """The protocol's samples (:func:`rbcdd.synth.protocol_samples`), or a small subset of them.

    ``per_negative`` keeps every closed-door sample but only that many (the simulator's seeded
    subset) of each state without a closed door, so a dataset can hold all the paper's
    positions and as many negatives, without five times as many scans.

    With ``limit`` each state contributes ``ceil(limit / len(states))`` positions (the
    simulator's seeded subset, spread over the grid); the states are then taken in turn until
    ``limit`` samples are chosen, so a small limit still mixes states. The result is in
    protocol order (grouped by state).

    Raises
    ------
    ParamError : an unknown state, an empty list of states, or a bad limit or heading error.
    """
    from rbcdd import synth

    if not states:
        raise ParamError(f"states must name at least one of {', '.join(synth.STATES)}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ParamError(f"limit must be a positive whole number; got {limit!r}")
    if per_negative is not None:
        if isinstance(per_negative, bool) or not isinstance(per_negative, int) or per_negative < 1:
            raise ParamError(f"per_negative must be a positive whole number; got {per_negative!r}")
        out: list[Sample] = []
        for state in states:
            out.extend(
                protocol_subset(
                    [state],
                    seed,
                    heading_error_deg,
                    noise,
                    None if state == "closed" else per_negative,
                )
            )
        if limit is not None and limit < len(out):
            out = [out[i] for i in spread_subset(len(out), limit)]
        return out
    per_state = None if limit is None else math.ceil(limit / len(states))
    samples = synth.protocol_samples(
        states=tuple(states),
        seed=seed,
        heading_error_deg=heading_error_deg,
        noise=noise,
        per_state=per_state,
    )
    if limit is None or limit >= len(samples):
        return samples
    by_state: dict[str, list[int]] = {}
    for i, s in enumerate(samples):
        by_state.setdefault(s.label, []).append(i)
    chosen: list[int] = []
    for group in itertools.zip_longest(*by_state.values()):
        chosen.extend(i for i in group if i is not None)
    return [samples[i] for i in sorted(chosen[:limit])]


def region_of(angle_deg: float | None) -> str | None:
    """Table 2 angle region of ``angle_deg`` (0-180 degrees), None outside it."""
    if angle_deg is None or not math.isfinite(angle_deg) or not -_EPS <= angle_deg <= 180 + _EPS:
        return None
    for name, upper in zip(REGIONS, _REGION_UPPER_DEG, strict=False):
        if angle_deg < upper:
            return name
    return REGIONS[-1]


def band_of(distance_m: float | None) -> str | None:
    """Table 2 distance band of ``distance_m`` (1.5-3.5 m), None outside it."""
    if distance_m is None or not math.isfinite(distance_m):
        return None
    if not 1.5 - _EPS <= distance_m <= 3.5 + _EPS:
        return None
    for name, upper in zip(BANDS, _BAND_UPPER_M, strict=False):
        if distance_m < upper - _EPS:
            return name
    return BANDS[-1]


@dataclass(frozen=True)
class Truth:
    """The ground truth of one scan, from its sidecar.

    Attributes
    ----------
    label : "closed", "open", "half_open", "wall", "niche", "none", or None when only
        ``closed_door`` was given.
    closed : whether the scan shows a closed door.
    door_center_sensor : (3,) centre of the closed door's face in the scan's own frame, metres.
    door_width_m, door_height_m : the door's size, metres.
    region, band : Table 2 cell, or None when unknown or outside the table.
    distance_m, angle_deg : the robot's position around the door centre.
    leaf_seen_m : how much of the leaf's width came back (simulated scans), metres, or None.
    """

    label: str | None
    closed: bool
    door_center_sensor: tuple[float, float, float] | None = None
    door_width_m: float | None = None
    door_height_m: float | None = None
    region: str | None = None
    band: str | None = None
    distance_m: float | None = None
    angle_deg: float | None = None
    leaf_seen_m: float | None = None


def _finite(side: Mapping[str, Any], key: str) -> float | None:
    v = side.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScanError(f"sidecar {key} must be a finite number; got {v!r}")
    return float(v)


def truth_from_sidecar(side: Mapping[str, Any]) -> Truth:
    """Read the ground-truth keys of a sidecar (CONVENTIONS.md).

    ``closed_door`` wins where given; otherwise the scan is closed when ``label`` is
    "closed". ``region`` and ``band`` are taken from the sidecar, or derived from
    ``angle_deg`` and ``distance_m``.

    Raises
    ------
    ScanError : no ground truth (neither ``label`` nor ``closed_door``), keys of the wrong type,
        or a ``label`` that contradicts ``closed_door``.
    """
    label = side.get("label")
    closed = side.get("closed_door")
    if not side:
        raise ScanError("no ground truth: no sidecar NAME.json beside the scan, or an empty one")
    if label is None and closed is None:
        raise ScanError("no ground truth: the sidecar has neither 'label' nor 'closed_door'")
    if label is not None and not isinstance(label, str):
        raise ScanError(f"sidecar label must be a string; got {label!r}")
    if closed is not None and not isinstance(closed, bool):
        raise ScanError(f"sidecar closed_door must be true or false; got {closed!r}")
    if closed is None:
        closed = label == "closed"
    elif label is not None and (label == "closed") != closed:
        raise ScanError(f"sidecar label {label!r} contradicts closed_door {closed}")
    centre = side.get("door_center_sensor")
    centre_t: tuple[float, float, float] | None = None
    if centre is not None:
        ok = isinstance(centre, list) and len(centre) == 3
        ok = ok and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in centre
        )
        if not ok:
            raise ScanError(
                f"sidecar door_center_sensor must be [x, y, z] in metres; got {centre!r}"
            )
        centre_t = (float(centre[0]), float(centre[1]), float(centre[2]))
    distance, angle = _finite(side, "distance_m"), _finite(side, "angle_deg")
    region, band = side.get("region"), side.get("band")
    if region is not None and region not in REGIONS:
        raise ScanError(f"sidecar region must be one of {', '.join(REGIONS)}; got {region!r}")
    if band is not None and band not in BANDS:
        raise ScanError(f"sidecar band must be one of {', '.join(BANDS)}; got {band!r}")
    return Truth(
        label=label,
        closed=closed,
        door_center_sensor=centre_t,
        door_width_m=_finite(side, "door_width_m"),
        door_height_m=_finite(side, "door_height_m"),
        region=region if region is not None else region_of(angle),
        band=band if band is not None else band_of(distance),
        distance_m=distance,
        angle_deg=angle,
        leaf_seen_m=_finite(side, "leaf_seen_width_m"),
    )


# --------------------------------------------------------------------------------------------
# Per-scan records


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
            "distance_m": _r(self.distance_m),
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
            "distance_m": _r(t.distance_m) if t else None,
            "angle_deg": _r(t.angle_deg) if t else None,
            "door_center_sensor": _vec(t.door_center_sensor) if t else None,
            "door_width_m": _r(t.door_width_m) if t else None,
            "door_height_m": _r(t.door_height_m) if t else None,
            "leaf_seen_width_m": _r(t.leaf_seen_m) if t else None,
            "predicted_center_sensor": _vec(self.predicted_center_sensor),
            "predicted_width_m": _r(self.predicted_width_m),
            "predicted_height_m": _r(self.predicted_height_m),
            "center_error_m": _r(self.center_error_m),
            "width_error_m": _r(self.width_error_m),
            "height_error_m": _r(self.height_error_m),
            "decided_by": self.decided_by.to_json() if self.decided_by else None,
            "reason": self.reason,
            "n_planes": self.n_planes,
            "heading_deg": _r(self.heading_deg),
            "heading_source": self.heading_source,
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "error": self.error,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> EvalRecord:
        """Rebuild a record from :meth:`to_json` output (values as rounded there)."""
        truth = None
        if d.get("closed_door") is not None:
            truth = Truth(
                label=d.get("label"),
                closed=bool(d["closed_door"]),
                door_center_sensor=_tvec(d.get("door_center_sensor")),
                door_width_m=d.get("door_width_m"),
                door_height_m=d.get("door_height_m"),
                region=d.get("region"),
                band=d.get("band"),
                distance_m=d.get("distance_m"),
                angle_deg=d.get("angle_deg"),
                leaf_seen_m=d.get("leaf_seen_width_m"),
            )
        dec = d.get("decided_by")
        return cls(
            task_id=int(d["task_id"]),
            name=str(d["name"]),
            file=d.get("file"),
            truth=truth,
            predicted_closed=d.get("predicted_closed_door"),
            predicted_center_sensor=_tvec(d.get("predicted_center_sensor")),
            predicted_width_m=d.get("predicted_width_m"),
            predicted_height_m=d.get("predicted_height_m"),
            center_error_m=d.get("center_error_m"),
            width_error_m=d.get("width_error_m"),
            height_error_m=d.get("height_error_m"),
            decided_by=DecidingRule(**dec) if dec else None,
            reason=d.get("reason"),
            n_planes=d.get("n_planes"),
            heading_deg=d.get("heading_deg"),
            heading_source=d.get("heading_source"),
            timings_ms=dict(d.get("timings_ms") or {}),
            error=d.get("error"),
        )


def _r(v: float | None, nd: int = 6) -> float | None:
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


def _failed(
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


def _message(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, RbcddError) else f"{type(exc).__name__}: {exc}"


def _load(task: EvalTask) -> Scan:
    from rbcdd.scan import load_scan, make_scan

    if task.path is not None:
        return load_scan(task.path)
    from rbcdd.synth import simulate

    assert task.sample is not None
    points, side = simulate(task.sample)
    heading = side.get("heading_deg")
    return make_scan(
        points,
        frame=side.get("frame", "body"),
        heading_deg=heading,
        heading_source="sidecar" if heading is not None else None,
        sidecar=side,
    )


def run_task(task: EvalTask, params_list: Sequence[Params]) -> list[EvalRecord]:
    """Load (or simulate) one scan and score it under each parameter set.

    The scan is loaded once, and the parameter sets share one :class:`rbcdd.pipeline.Pipeline`,
    so only the stages from the first section that differs are recomputed. Never raises for a
    bad scan: a scan that cannot be loaded, has no ground truth or makes a stage fail gives a
    failed record (``error`` set).

    Returns
    -------
    list[EvalRecord] : one per parameter set, in order.
    """
    from rbcdd.pipeline import Pipeline

    t0 = time.perf_counter()
    try:
        scan = _load(task)
    except Exception as exc:  # a bad file, or a simulator failure: a failed scan, not a crash
        return [_failed(task, _message(exc))] * len(params_list)
    load_ms = (time.perf_counter() - t0) * 1000.0
    try:
        truth = truth_from_sidecar(scan.sidecar)
    except RbcddError as exc:
        return [_failed(task, _message(exc), load_ms=load_ms)] * len(params_list)
    pipeline = Pipeline(scan)
    out: list[EvalRecord] = []
    for params in params_list:
        try:
            result = pipeline.run(params)
        except Exception as exc:  # StageError names the stage; anything else is reported too
            out.append(_failed(task, _message(exc), truth, load_ms))
            continue
        out.append(
            record_from_result(
                result, truth, task_id=task.task_id, name=task.name, file=task.path, load_ms=load_ms
            )
        )
    return out


def _run_chunk(
    chunk: Sequence[EvalTask], params_list: Sequence[Params]
) -> list[tuple[int, list[EvalRecord]]]:
    """Worker entry point: ``(task_id, records)`` for each task of a chunk."""
    return [(t.task_id, run_task(t, params_list)) for t in chunk]


_BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _ignore_sigint() -> None:
    """Process-pool initializer: the parent handles Ctrl-C and cancels what is queued."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


# --------------------------------------------------------------------------------------------
# Executors


def _chunks(
    tasks: Sequence[EvalTask], n_slots: int, chunk_size: int | None
) -> list[list[EvalTask]]:
    size = chunk_size or max(1, min(8, math.ceil(len(tasks) / (max(1, n_slots) * 16))))
    return [list(tasks[i : i + size]) for i in range(0, len(tasks), size)]


def run_tasks(
    tasks: Sequence[EvalTask],
    params_list: Sequence[Params],
    *,
    workers: int = 1,
    dask_address: str | None = None,
    progress: Progress | None = None,
    chunk_size: int | None = None,
) -> list[list[EvalRecord]]:
    """Run every task under every parameter set, on the chosen executor.

    Parameters
    ----------
    tasks : the scans (task ids must be unique).
    params_list : one or more parameter sets; each scan is loaded once for all of them.
    workers : 1 runs in this process; more uses that many local processes (started with
        "spawn", so a script calling this needs the ``if __name__ == "__main__":`` guard).
    dask_address : ``tcp://HOST:PORT`` of an existing Dask scheduler; overrides ``workers``.
    progress : ``progress(done, total)`` as scans finish.
    chunk_size : tasks per job sent to a worker (default: small enough for a smooth progress
        bar, at most 8).

    Returns
    -------
    list[list[EvalRecord]] : ``[i][j]`` is task ``i`` (in task-id order) under ``params_list[j]``.

    Raises
    ------
    ParamError : ``workers`` below 1, or no parameter set.
    RbcddError : the Dask scheduler cannot be reached, dask is not installed, or a worker
        process died.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParamError(f"workers must be a whole number of at least 1; got {workers!r}")
    if not params_list:
        raise ParamError("at least one parameter set is needed")
    if len({t.task_id for t in tasks}) != len(tasks):
        raise ParamError("task ids must be unique")
    params_t = tuple(params_list)
    total = len(tasks)
    results: dict[int, list[EvalRecord]] = {}

    def collect(chunk_out: list[tuple[int, list[EvalRecord]]]) -> None:
        for tid, recs in chunk_out:
            results[tid] = recs
        if progress is not None:
            progress(len(results), total)

    if dask_address is not None:
        _run_dask(tasks, params_t, dask_address, chunk_size, collect)
    elif workers == 1 or total <= 1:
        for t in tasks:
            collect([(t.task_id, run_task(t, params_t))])
    else:
        _run_processes(tasks, params_t, workers, chunk_size, collect)
    return [results[tid] for tid in sorted(results)]


def _run_processes(
    tasks: Sequence[EvalTask],
    params_t: tuple[Params, ...],
    workers: int,
    chunk_size: int | None,
    collect: Callable[[list[tuple[int, list[EvalRecord]]]], None],
) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # spawn, not fork: forking a process that runs threads (Open3D, Dask) can deadlock
    ctx = multiprocessing.get_context("spawn")
    n = min(workers, len(tasks))
    # one BLAS thread per worker: the workers already fill the cores, and OpenBLAS threads
    # spinning against each other make small matrix products tens of times slower
    saved = {k: os.environ.get(k) for k in _BLAS_THREAD_VARS}
    os.environ.update(dict.fromkeys(_BLAS_THREAD_VARS, "1"))  # inherited by the workers
    ex = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_ignore_sigint)
    try:
        futures = [ex.submit(_run_chunk, c, params_t) for c in _chunks(tasks, n, chunk_size)]
        for fut in as_completed(futures):
            collect(fut.result())
    except BrokenProcessPool as exc:
        raise RbcddError(
            f"a worker process died ({exc}): out of memory? (a script that starts workers "
            "must guard its code with if __name__ == '__main__')"
        ) from None
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    ex.shutdown(wait=True)


def _run_dask(
    tasks: Sequence[EvalTask],
    params_t: tuple[Params, ...],
    address: str,
    chunk_size: int | None,
    collect: Callable[[list[tuple[int, list[EvalRecord]]]], None],
) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RbcddError(
            "--dask needs dask.distributed: pip install 'dask[distributed]' (or 'rbcdd[dask]')"
        ) from None
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise RbcddError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    futures: list[Any] = []
    try:
        n_slots = max(1, sum(client.nthreads().values()))
        chunks = _chunks(tasks, n_slots, chunk_size)
        futures = client.map(_run_chunk, chunks, params_list=params_t, pure=False)
        for fut in as_completed(futures, loop=client.loop):
            try:
                out = fut.result()
            except Exception as exc:
                one_line = " ".join(str(exc).split())
                raise RbcddError(
                    f"a Dask worker failed: {type(exc).__name__}: {one_line} "
                    "(are rbcdd and its dependencies installed on the workers?)"
                ) from None
            collect(out)
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()


# --------------------------------------------------------------------------------------------
# The report


@dataclass(frozen=True)
class Cell:
    """One cell of a rate table: ``hits`` of ``n`` scans."""

    n: int
    hits: int

    @property
    def rate(self) -> float | None:
        """``hits / n``, None when there are no scans."""
        return self.hits / self.n if self.n else None


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "median": None, "p90": None}
    a = np.asarray(values, dtype=np.float64)
    return {"n": len(a), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}


@dataclass(frozen=True)
class EvalReport:
    """Every record of an evaluation, and the metrics computed from them.

    Attributes
    ----------
    records : one per scan, sorted by task id.
    params : the parameters evaluated.
    source : what was evaluated (``{"kind": "files", ...}`` or ``{"kind": "protocol", ...}``).
    executor : ``{"kind": "serial" | "processes" | "dask", "workers": int, "address": str|None}``.
    wall_time_s : wall time of the whole run, seconds.
    """

    records: tuple[EvalRecord, ...]
    params: Params = field(default_factory=Params)
    source: dict[str, Any] = field(default_factory=dict)
    executor: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None

    @property
    def scored(self) -> list[EvalRecord]:
        """The records with a verdict and a ground truth."""
        return [r for r in self.records if not r.failed]

    @property
    def failed(self) -> list[EvalRecord]:
        """The records that could not be scored."""
        return [r for r in self.records if r.failed]

    @property
    def wrong(self) -> list[EvalRecord]:
        """Every wrong verdict (missed doors and false alarms), in task order."""
        return [r for r in self.scored if not r.correct]

    def counts(self) -> dict[str, int]:
        """Numbers of scans: ``scans``, ``scored``, ``failed``, ``tp``, ``fn``, ``fp``, ``tn``."""
        out = {
            "scans": len(self.records),
            "scored": 0,
            "failed": 0,
            "tp": 0,
            "fn": 0,
            "fp": 0,
            "tn": 0,
        }
        for r in self.records:
            out[r.outcome] += 1
        out["scored"] = out["scans"] - out["failed"]
        return out

    def table2(self, min_leaf_seen_m: float | None = None) -> dict[tuple[str, str], Cell]:
        """Closed-door detection by (region, band), every cell present (the method's Table 2).

        ``min_leaf_seen_m``: count only the scans known to show at least this much of the leaf's
        width (a simulated scan's ``leaf_seen_width_m``).
        """
        cells = {(r, b): [0, 0] for r in REGIONS for b in BANDS}
        for rec in self.scored:
            t = rec.truth
            assert t is not None
            if min_leaf_seen_m is not None and (
                t.leaf_seen_m is None or t.leaf_seen_m < min_leaf_seen_m
            ):
                continue
            if t.closed and t.region is not None and t.band is not None:
                cells[(t.region, t.band)][0] += 1
                cells[(t.region, t.band)][1] += int(bool(rec.predicted_closed))
        return {k: Cell(n, h) for k, (n, h) in cells.items()}

    def detection(self) -> Cell:
        """Every scored closed-door scan, detected or not (the table's total)."""
        c = self.counts()
        return Cell(c["tp"] + c["fn"], c["tp"])

    def detection_by_leaf_seen(self) -> list[tuple[float, float, Cell]]:
        """Closed-door detection by how much of the leaf's width came back: ``(from_m, to_m,
        cell)`` per bin of :data:`LEAF_SEEN_EDGES_M` (the last open above: ``to_m`` infinite);
        empty when no scan carries ``leaf_seen_width_m``."""
        seen = [
            (r.truth.leaf_seen_m, bool(r.predicted_closed))
            for r in self.scored
            if r.truth is not None and r.truth.closed and r.truth.leaf_seen_m is not None
        ]
        if not seen:
            return []
        edges = (*LEAF_SEEN_EDGES_M, math.inf)
        out = []
        for lo, hi in itertools.pairwise(edges):
            hits = [d for w, d in seen if lo <= w < hi]
            out.append((lo, hi, Cell(len(hits), sum(hits))))
        return out

    def false_positive_rates(self) -> dict[str, Cell]:
        """False alarms by negative state; the five states always, other labels as they occur."""
        cells: dict[str, list[int]] = {s: [0, 0] for s in NEGATIVE_STATES}
        for rec in self.scored:
            t = rec.truth
            assert t is not None
            if not t.closed:
                c = cells.setdefault(t.label or "unlabelled", [0, 0])
                c[0] += 1
                c[1] += int(bool(rec.predicted_closed))
        return {k: Cell(n, h) for k, (n, h) in cells.items()}

    def false_positives(self) -> Cell:
        """Every scored scan without a closed door, and how many were called doors."""
        c = self.counts()
        return Cell(c["fp"] + c["tn"], c["fp"])

    @property
    def accuracy(self) -> float | None:
        """Correct verdicts over scored scans (the method's equation 1)."""
        c = self.counts()
        return (c["tp"] + c["tn"]) / c["scored"] if c["scored"] else None

    @property
    def precision(self) -> float | None:
        """True positives over every scan called a closed door."""
        c = self.counts()
        return c["tp"] / (c["tp"] + c["fp"]) if c["tp"] + c["fp"] else None

    @property
    def recall(self) -> float | None:
        """True positives over every closed-door scan (the detection rate)."""
        return self.detection().rate

    def center_error(self) -> dict[str, float | int | None]:
        """``n``, ``median`` and ``p90`` of the centre error of true positives, metres."""
        return _stats([r.center_error_m for r in self.scored if r.center_error_m is not None])

    def size_error(self) -> dict[str, dict[str, float | int | None]]:
        """``width``, ``height``: ``n``, ``median``, ``p90`` of the absolute size error, metres."""
        return {
            "width": _stats(
                [abs(r.width_error_m) for r in self.scored if r.width_error_m is not None]
            ),
            "height": _stats(
                [abs(r.height_error_m) for r in self.scored if r.height_error_m is not None]
            ),
        }

    def timings(self) -> dict[str, dict[str, float | int | None]]:
        """Per timing key (:data:`TIMING_ORDER` first): ``n``, ``median``, ``p90``, milliseconds."""
        values: dict[str, list[float]] = {}
        for r in self.records:
            if r.predicted_closed is None:
                continue
            for k, v in r.timings_ms.items():
                values.setdefault(k, []).append(v)
        keys = [k for k in TIMING_ORDER if k in values] + sorted(set(values) - set(TIMING_ORDER))
        return {k: _stats(values[k]) for k in keys}

    @property
    def throughput(self) -> float | None:
        """Scans per second of wall time."""
        if not self.wall_time_s or not self.records:
            return None
        return len(self.records) / self.wall_time_s

    def to_json(self, include_records: bool = True) -> dict[str, Any]:
        """The report as JSON-able data (what ``rbcdd eval --out`` writes).

        Keys: ``format``, ``source``, ``executor``, ``wall_time_s``, ``scans_per_s``,
        ``params``, ``counts``, ``accuracy``, ``precision``, ``recall``, ``detection``,
        ``table2``, ``detection_by_leaf_seen`` and ``table2_leaf_seen`` (simulated scans that
        say how much leaf came back; empty and null otherwise), ``false_positive``,
        ``false_positive_rates``, ``center_error_m``, ``size_error_m``, ``timings_ms``,
        ``wrong``, ``failed`` and (unless left out) ``records``. Rates are fractions in
        [0, 1], or null when nothing was counted.
        """

        def cell(c: Cell) -> dict[str, Any]:
            return {"n": c.n, "hits": c.hits, "rate": _r(c.rate)}

        def stats(s: Mapping[str, Any]) -> dict[str, Any]:
            return {k: (v if k == "n" else _r(v)) for k, v in s.items()}

        out: dict[str, Any] = {
            "format": REPORT_FORMAT,
            "source": self.source,
            "executor": self.executor,
            "wall_time_s": _r(self.wall_time_s, 3),
            "scans_per_s": _r(self.throughput, 3),
            "params": self.params.to_dict(),
            "counts": self.counts(),
            "accuracy": _r(self.accuracy),
            "precision": _r(self.precision),
            "recall": _r(self.recall),
            "detection": cell(self.detection()),
            "table2": [{"region": r, "band": b, **cell(c)} for (r, b), c in self.table2().items()],
            "detection_by_leaf_seen": [
                {"from_m": lo, "to_m": None if math.isinf(hi) else hi, **cell(c)}
                for lo, hi, c in self.detection_by_leaf_seen()
            ],
            "table2_leaf_seen": {
                "min_leaf_seen_m": LEAF_SEEN_MIN_M,
                "cells": [
                    {"region": r, "band": b, **cell(c)}
                    for (r, b), c in self.table2(LEAF_SEEN_MIN_M).items()
                ],
            }
            if self.detection_by_leaf_seen()
            else None,
            "false_positive": cell(self.false_positives()),
            "false_positive_rates": {s: cell(c) for s, c in self.false_positive_rates().items()},
            "center_error_m": stats(self.center_error()),
            "size_error_m": {k: stats(v) for k, v in self.size_error().items()},
            "timings_ms": {k: stats(v) for k, v in self.timings().items()},
            "wrong": [_wrong_json(r) for r in self.wrong],
            "failed": [
                {
                    "task_id": r.task_id,
                    "name": r.name,
                    "file": r.file,
                    "error": r.error or "no verdict",
                }
                for r in self.failed
            ],
        }
        if include_records:
            out["records"] = [r.to_json() for r in self.records]
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> EvalReport:
        """Rebuild a report from :meth:`to_json` output (with its ``records``).

        Raises
        ------
        ParamError : not a report of this format, or without records.
        """
        if not isinstance(data, Mapping) or data.get("format") != REPORT_FORMAT:
            raise ParamError(f"not an rbcdd evaluation report (format {REPORT_FORMAT!r})")
        if "records" not in data:
            raise ParamError("the report has no records (written with include_records=False)")
        return cls(
            records=tuple(EvalRecord.from_json(r) for r in data["records"]),
            params=Params.from_dict(data.get("params") or {}),
            source=dict(data.get("source") or {}),
            executor=dict(data.get("executor") or {}),
            wall_time_s=data.get("wall_time_s"),
        )


def _wrong_json(r: EvalRecord) -> dict[str, Any]:
    t = r.truth
    assert t is not None
    return {
        "task_id": r.task_id,
        "name": r.name,
        "file": r.file,
        "label": t.label,
        "outcome": r.outcome,
        "region": t.region,
        "band": t.band,
        "decided_by": r.decided_by.to_json() if r.decided_by else None,
        "summary": r.decided_by.describe() if r.decided_by else "",
    }


def evaluate(
    tasks: Sequence[EvalTask],
    params: Params | None = None,
    *,
    workers: int = 1,
    dask_address: str | None = None,
    progress: Progress | None = None,
    source: Mapping[str, Any] | None = None,
    chunk_size: int | None = None,
) -> EvalReport:
    """Evaluate ``params`` on every task.

    Parameters
    ----------
    tasks : the dataset (:func:`file_tasks`, :func:`sample_tasks`).
    params : the pipeline's parameters (default: the method's).
    workers, dask_address, progress, chunk_size : see :func:`run_tasks`.
    source : description of the dataset, kept in the report.

    Returns
    -------
    EvalReport
    """
    params = params or Params()
    t0 = time.perf_counter()
    rows = run_tasks(
        tasks,
        [params],
        workers=workers,
        dask_address=dask_address,
        progress=progress,
        chunk_size=chunk_size,
    )
    return EvalReport(
        records=tuple(r[0] for r in rows),
        params=params,
        source=dict(source or {}),
        executor=_executor(workers, dask_address, len(tasks)),
        wall_time_s=time.perf_counter() - t0,
    )


def _executor(workers: int, dask_address: str | None, n: int) -> dict[str, Any]:
    if dask_address is not None:
        return {"kind": "dask", "workers": None, "address": dask_address}
    if workers == 1 or n <= 1:
        return {"kind": "serial", "workers": 1, "address": None}
    return {"kind": "processes", "workers": min(workers, n), "address": None}


# --------------------------------------------------------------------------------------------
# Sweeps


def _parse_value(dotted: str, type_name: str, text: str) -> Any:
    s = text.strip()
    if "None" in type_name and s.lower() in ("none", "null", ""):
        return None
    if not s:
        raise ParamError(f"{dotted}: empty value")
    base = type_name.split("|")[0].strip()
    if base == "bool":
        if s.lower() in ("true", "yes", "on", "1"):
            return True
        if s.lower() in ("false", "no", "off", "0"):
            return False
        raise ParamError(f"{dotted} must be true or false; got {s!r}")
    if base == "int":
        try:
            return int(s)
        except ValueError:
            raise ParamError(f"{dotted} must be a whole number; got {s!r}") from None
    if base == "float":
        try:
            value = float(s)
        except ValueError:
            raise ParamError(f"{dotted} must be a number; got {s!r}") from None
        if not math.isfinite(value):
            raise ParamError(f"{dotted} must be a finite number; got {s!r}")
        return value
    return s


def parse_grid_spec(spec: str, base: Params | None = None) -> tuple[str, tuple[Any, ...]]:
    """Parse one ``"section.field=v1,v2,..."`` grid axis.

    Each value is converted to the field's type and checked against its range.

    Returns
    -------
    (dotted name, values)

    Raises
    ------
    ParamError : no ``=``, an unknown section or field, an empty or repeated value, or a value
        of the wrong type or out of range; the message names the field.
    """
    base = base or Params()
    name, sep, rest = spec.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ParamError(
            f"grid spec {spec!r} must look like section.field=v1,v2 "
            "(e.g. rules.width_tol_m=0.1,0.2)"
        )
    section, _, fname = name.partition(".")
    if section not in STAGE_PARAMS or not fname:
        raise ParamError(
            f"grid spec {spec!r}: unknown parameter {name!r}; sections: {', '.join(STAGE_PARAMS)}"
        )
    fields = {f.name: f for f in dataclasses.fields(STAGE_PARAMS[section])}  # type: ignore[arg-type]
    if fname not in fields:
        raise ParamError(
            f"grid spec {spec!r}: unknown parameter {name!r}; {section} has {', '.join(fields)}"
        )
    texts = rest.split(",")
    if not rest.strip():
        raise ParamError(f"grid spec {spec!r}: {name} has no values")
    values = tuple(_parse_value(name, str(fields[fname].type), t) for t in texts)
    if len(set(values)) != len(values):
        raise ParamError(f"grid spec {spec!r}: {name} repeats a value")
    for v in values:
        try:
            base.replace(name, v)
        except ParamError as exc:
            raise ParamError(f"grid spec {spec!r}: {exc}") from None
    return name, values


def parse_grid(specs: Sequence[str], base: Params | None = None) -> dict[str, tuple[Any, ...]]:
    """Parse every ``--grid`` axis (see :func:`parse_grid_spec`), in order.

    Raises
    ------
    ParamError : a bad spec, no spec, or a field given twice.
    """
    if not specs:
        raise ParamError("a sweep needs at least one grid axis (--grid section.field=v1,v2)")
    grid: dict[str, tuple[Any, ...]] = {}
    for spec in specs:
        name, values = parse_grid_spec(spec, base)
        if name in grid:
            raise ParamError(f"grid spec {spec!r}: {name} is given twice")
        grid[name] = values
    return grid


def grid_combinations(
    grid: Mapping[str, Sequence[Any]], base: Params | None = None
) -> list[tuple[dict[str, Any], Params]]:
    """Every combination of the grid (last axis fastest), as (assignment, parameters).

    Raises
    ------
    ParamError : a combination is inconsistent (e.g. a width tolerance not below the width);
        the message names the combination and the field.
    """
    base = base or Params()
    names = list(grid)
    out: list[tuple[dict[str, Any], Params]] = []
    for values in itertools.product(*(grid[n] for n in names)):
        assignment = dict(zip(names, values, strict=True))
        p = base
        try:
            for n, v in assignment.items():
                p = p.replace(n, v)
        except ParamError as exc:
            combo = ", ".join(f"{n}={v}" for n, v in assignment.items())
            raise ParamError(f"grid combination {combo}: {exc}") from None
        out.append((assignment, p))
    return out


@dataclass(frozen=True)
class SweepEntry:
    """One grid combination and its report."""

    assignment: dict[str, Any]
    report: EvalReport


def _rank_key(e: tuple[int, SweepEntry]) -> tuple[float, float, float, int]:
    i, entry = e
    r = entry.report
    fp = r.false_positives().rate
    return (
        -(r.accuracy if r.accuracy is not None else -1.0),
        -(r.recall if r.recall is not None else -1.0),
        fp if fp is not None else 2.0,
        i,
    )


@dataclass(frozen=True)
class SweepResult:
    """Every combination of a sweep, in grid order; :meth:`ranked` orders them by accuracy.

    Attributes
    ----------
    grid : field -> values, as given.
    entries : one per combination, in grid order.
    base_params : the parameters the grid varies.
    source, executor, wall_time_s : as in :class:`EvalReport`.
    """

    grid: dict[str, tuple[Any, ...]]
    entries: tuple[SweepEntry, ...]
    base_params: Params = field(default_factory=Params)
    source: dict[str, Any] = field(default_factory=dict)
    executor: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None

    def ranked(self) -> list[SweepEntry]:
        """Best first: accuracy, then recall, then fewer false positives, then grid order."""
        return [e for _, e in sorted(enumerate(self.entries), key=_rank_key)]

    def to_json(self) -> dict[str, Any]:
        """``format`` ("rbcdd-sweep/1"), ``grid``, ``base_params``, ``source``, ``executor``,
        ``wall_time_s`` and ``ranking``: per combination, best first, ``rank``, ``params`` (the
        assignment), ``accuracy``, ``precision``, ``recall``, ``false_positive_rate``,
        ``center_error_median_m``, ``counts`` and ``report`` (:meth:`EvalReport.to_json`
        without records)."""
        ranking = []
        for rank, e in enumerate(self.ranked(), start=1):
            r = e.report
            ranking.append(
                {
                    "rank": rank,
                    "params": e.assignment,
                    "accuracy": _r(r.accuracy),
                    "precision": _r(r.precision),
                    "recall": _r(r.recall),
                    "false_positive_rate": _r(r.false_positives().rate),
                    "center_error_median_m": _r(r.center_error()["median"]),
                    "counts": r.counts(),
                    "report": r.to_json(include_records=False),
                }
            )
        return {
            "format": "rbcdd-sweep/1",
            "grid": {k: list(v) for k, v in self.grid.items()},
            "base_params": self.base_params.to_dict(),
            "source": self.source,
            "executor": self.executor,
            "wall_time_s": _r(self.wall_time_s, 3),
            "ranking": ranking,
        }


def sweep(
    tasks: Sequence[EvalTask],
    grid: Mapping[str, Sequence[Any]],
    params: Params | None = None,
    *,
    workers: int = 1,
    dask_address: str | None = None,
    progress: Progress | None = None,
    source: Mapping[str, Any] | None = None,
    chunk_size: int | None = None,
) -> SweepResult:
    """Evaluate every combination of ``grid`` (field -> values) on ``tasks``.

    Each scan is loaded or simulated once and its stages are cached across combinations.

    Returns
    -------
    SweepResult

    Raises
    ------
    ParamError : an inconsistent combination (before anything runs).
    """
    base = params or Params()
    combos = grid_combinations(grid, base)
    t0 = time.perf_counter()
    rows = run_tasks(
        tasks,
        [p for _, p in combos],
        workers=workers,
        dask_address=dask_address,
        progress=progress,
        chunk_size=chunk_size,
    )
    wall = time.perf_counter() - t0
    executor = _executor(workers, dask_address, len(tasks))
    entries = tuple(
        SweepEntry(
            assignment, EvalReport(tuple(r[j] for r in rows), p, dict(source or {}), executor, wall)
        )
        for j, (assignment, p) in enumerate(combos)
    )
    return SweepResult(
        {k: tuple(v) for k, v in grid.items()}, entries, base, dict(source or {}), executor, wall
    )


# --------------------------------------------------------------------------------------------
# Text


def _pct(rate: float | None) -> str:
    return "—" if rate is None else f"{100 * rate:.2f}%"


def _m(v: float | int | None) -> str:
    return "—" if v is None else f"{v:.3f}"


def _table(rows: Sequence[Sequence[str]], right: Sequence[bool]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return [
        "  ".join(
            c.rjust(w) if right[i] else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ).rstrip()
        for r in rows
    ]


def format_table2(report: EvalReport) -> str:
    """The method's Table 2: a row per (angle region, distance band) with NOS and the rate."""
    rows = [["Angle", "Distance", "NOS", "Detected", "RBCDD"]]
    cells = report.table2()
    for region in REGIONS:
        for j, band in enumerate(BANDS):
            c = cells[(region, band)]
            rows.append([region if j == 0 else "", band, str(c.n), str(c.hits), _pct(c.rate)])
    d = report.detection()
    rows.append(["Total", "", str(d.n), str(d.hits), _pct(d.rate)])
    return "\n".join(_table(rows, [False, False, True, True, True]))


def format_grid(report: EvalReport, min_leaf_seen_m: float | None = None) -> str:
    """Table 2 as a grid: a row per angle region, a column per band, ``rate (NOS)`` cells
    (``min_leaf_seen_m``: as :meth:`EvalReport.table2`)."""
    cells = report.table2(min_leaf_seen_m)
    rows = [["Angle \\ m", *BANDS]]
    for region in REGIONS:
        row = [region]
        for band in BANDS:
            c = cells[(region, band)]
            row.append("—" if c.rate is None else f"{100 * c.rate:.0f}% ({c.n})")
        rows.append(row)
    return "\n".join(_table(rows, [False] + [True] * len(BANDS)))


def describe_source(source: Mapping[str, Any]) -> str:
    """A few words saying what was evaluated, from a report's ``source``."""
    kind = source.get("kind")
    limit = f", limit {source['limit']}" if source.get("limit") else ""
    if kind == "protocol":
        err = source.get("heading_error_deg") or 0
        per = source.get("per_negative")
        each = f", {per} per negative state" if per else ""
        return (
            f"protocol seed {source.get('seed')}, {','.join(source.get('states') or [])}"
            f"{each}, {source.get('noise')} noise, heading error ±{err:g}°{limit}"
        )
    if kind == "files":
        return f"files in {', '.join(map(str, source.get('paths') or []))}{limit}"
    return "scans"


def format_report(report: EvalReport) -> str:
    """The whole report as text tables for people."""
    c = report.counts()
    what = describe_source(report.source)
    ex = report.executor
    how = ex.get("kind", "serial")
    if how == "processes":
        how = f"{ex.get('workers')} processes"
    elif how == "dask":
        how = f"Dask at {ex.get('address')}"
    speed = (
        f", {report.wall_time_s:.1f} s ({report.throughput:.2f} scans/s)"
        if report.throughput
        else ""
    )
    lines = [
        f"Evaluated {c['scans']} scans ({what}): {c['scored']} scored, {c['failed']} failed; "
        f"{how}{speed}",
        "",
        "Closed-door detection rate by angle region and distance band (Table 2)",
        format_table2(report),
        "",
        format_grid(report),
        "",
    ]
    by_leaf = report.detection_by_leaf_seen()
    if by_leaf:
        lines.append("Closed-door detection by the width of leaf that came back (simulated)")
        rows = [["Leaf seen (m)", "NOS", "Detected", "Rate"]]
        for lo, hi, cell in by_leaf:
            span = f"{lo:.2f}+" if math.isinf(hi) else f"{lo:.2f}-{hi:.2f}"
            rows.append([span, str(cell.n), str(cell.hits), _pct(cell.rate)])
        lines += _table(rows, [False, True, True, True])
        lines += [
            "",
            f"Table 2 over the closed doors with at least {LEAF_SEEN_MIN_M:.2f} m of leaf in view",
            format_grid(report, LEAF_SEEN_MIN_M),
            "",
        ]
    lines.append("False positives by negative state")
    rows = [["State", "NOS", "False alarms", "Rate"]]
    for state, cell in report.false_positive_rates().items():
        rows.append([state, str(cell.n), str(cell.hits), _pct(cell.rate)])
    fp = report.false_positives()
    rows.append(["Total", str(fp.n), str(fp.hits), _pct(fp.rate)])
    lines += _table(rows, [False, True, True, True])
    ce, se = report.center_error(), report.size_error()
    lines += [
        "",
        f"Accuracy  {_pct(report.accuracy)}  ({c['tp'] + c['tn']} of {c['scored']})",
        f"Precision {_pct(report.precision)}  ({c['tp']} of {c['tp'] + c['fp']} called closed)",
        f"Recall    {_pct(report.recall)}  ({c['tp']} of {c['tp'] + c['fn']} closed doors)",
        f"Centre error of true positives: median {_m(ce['median'])} m, "
        f"90th percentile {_m(ce['p90'])} m (n={ce['n']})",
        f"Size error |measured - true|: width median {_m(se['width']['median'])} m, "
        f"height median {_m(se['height']['median'])} m (n={se['width']['n']})",
        "",
        "Time per scan (ms)",
    ]
    rows = [["Stage", "median", "p90"]]
    for k, s in report.timings().items():
        rows.append([k, f"{s['median']:.1f}", f"{s['p90']:.1f}"])
    lines += _table(rows, [False, True, True])
    wrong = report.wrong
    lines += ["", f"Wrong verdicts ({len(wrong)})" if wrong else "Wrong verdicts: none"]
    for r in wrong:
        t = r.truth
        assert t is not None
        where = f"{t.region} deg, {t.band} m" if t.region and t.band else "position unknown"
        why = r.decided_by.describe() if r.decided_by else r.outcome
        label = t.label or ("closed" if t.closed else "no closed door")
        lines.append(f"  {r.name}  [{label}, {where}]  {why}")
    failed = report.failed
    if failed:
        lines += ["", f"Failed scans ({len(failed)})"]
        lines += [f"  {r.file or r.name}: {r.error or 'no verdict'}" for r in failed]
    return "\n".join(lines)


def format_sweep(result: SweepResult) -> str:
    """The sweep's combinations ranked by accuracy, as a text table."""
    names = list(result.grid)
    rows = [["#", *names, "accuracy", "precision", "recall", "FP rate", "centre med m", "failed"]]
    for rank, e in enumerate(result.ranked(), start=1):
        r = e.report
        rows.append(
            [
                str(rank),
                *(str(e.assignment[n]) for n in names),
                _pct(r.accuracy),
                _pct(r.precision),
                _pct(r.recall),
                _pct(r.false_positives().rate),
                _m(r.center_error()["median"]),
                str(r.counts()["failed"]),
            ]
        )
    n = len(result.entries[0].report.records) if result.entries else 0
    head = f"Sweep of {len(result.entries)} combinations over {n} scans"
    head += f" ({describe_source(result.source)})"
    if result.wall_time_s:
        head += f", {result.wall_time_s:.1f} s"
    return "\n".join([head, *_table(rows, [True] + [False] * len(names) + [True] * 6)])


# --------------------------------------------------------------------------------------------
# Figure


def plot_heatmap(report: EvalReport, path: str | Path) -> Path:
    """Draw the detection rate over angle and distance, as seen from above, and save it.

    The left panel is the half disc in front of the door, to scale (the door at the centre,
    the wall along the diameter): each ring sector is one Table 2 cell, coloured by detection
    rate and annotated with the rate and the number of scans. The right panel shows the
    false-positive rate by negative state.

    Parameters
    ----------
    report : the evaluation.
    path : the image file (PNG, SVG or PDF, by its suffix).

    Returns
    -------
    Path : ``path``.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle, Wedge
    from matplotlib.ticker import PercentFormatter

    cmap = matplotlib.colormaps["RdYlGn"]
    norm = Normalize(0.5, 1.0)
    fig = Figure(figsize=(13.0, 5.6), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.75, 1.0))
    ax = fig.add_subplot(grid[0, 0])
    ax_fp = fig.add_subplot(grid[0, 1])
    cells = report.table2()
    edges_deg = (0.0, *_REGION_UPPER_DEG, 180.0)
    edges_m = (1.5, *_BAND_UPPER_M, 3.5)
    for i, region in enumerate(REGIONS):
        a0, a1 = edges_deg[i], edges_deg[i + 1]
        for j, band in enumerate(BANDS):
            r0, r1 = edges_m[j], edges_m[j + 1]
            c = cells[(region, band)]
            colour = (0.9, 0.9, 0.9, 1.0) if c.rate is None else cmap(norm(c.rate))
            ax.add_patch(
                Wedge(
                    (0.0, 0.0),
                    r1,
                    a0,
                    a1,
                    width=r1 - r0,
                    facecolor=colour,
                    edgecolor="white",
                    linewidth=1.5,
                    hatch="//" if c.rate is None else None,
                )
            )
            mid, rm = math.radians((a0 + a1) / 2), (r0 + r1) / 2
            if c.rate is None:
                label, dark = "—", False
            else:
                label = f"{100 * c.rate:.0f}%\nn={c.n}"
                red, green, blue = colour[:3]
                dark = 0.299 * red + 0.587 * green + 0.114 * blue < 0.45
            ax.text(
                rm * math.cos(mid),
                rm * math.sin(mid),
                label,
                ha="center",
                va="center",
                fontsize=7.5 if a1 - a0 < 45 else 9,
                color="white" if dark else "black",
            )
        # the angle at each region edge, outside the rings
        ax.text(
            3.72 * math.cos(math.radians(a0)),
            3.72 * math.sin(math.radians(a0)),
            f"{a0:.0f}°",
            ha="center",
            va="center",
            fontsize=9,
        )
    ax.text(-3.72, 0.0, "180°", ha="center", va="center", fontsize=9)
    # the wall along the diameter, and the door (to scale) in it
    ax.add_patch(Rectangle((-3.6, -0.12), 7.2, 0.12, facecolor="0.55", edgecolor="none"))
    ax.add_patch(Rectangle((-0.45, -0.12), 0.9, 0.12, facecolor="saddlebrown", edgecolor="none"))
    ax.text(0.0, 0.12, "door (0.9 m)", ha="center", va="bottom", fontsize=9, color="saddlebrown")
    ax.text(0.0, -0.2, "wall", ha="center", va="top", fontsize=9, color="0.35")
    for r in edges_m:  # distances along the wall line, on both sides of the door
        for x in (r, -r):
            ax.text(
                x,
                -0.2,
                f"{r:g} m" if r == edges_m[-1] else f"{r:g}",
                ha="center",
                va="top",
                fontsize=8,
            )
    ax.set_xlim(-3.95, 3.95)
    ax.set_ylim(-0.55, 3.9)
    ax.set_aspect("equal")
    ax.axis("off")
    d = report.detection()
    ax.set_title(
        f"Closed-door detection rate by robot position: overall {_pct(d.rate)} (n={d.n}), "
        f"accuracy {_pct(report.accuracy)}\nangle from the wall line (90° = straight in front), "
        "distance from the door centre",
        fontsize=11,
    )
    sm = ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=ax, orientation="horizontal", fraction=0.04, pad=0.01, shrink=0.5)
    cb.set_label("detection rate (50% and below in the darkest red); grey hatched: no scans")
    cb.ax.xaxis.set_major_formatter(PercentFormatter(1.0))
    fps = [(s, c) for s, c in report.false_positive_rates().items()]
    ys = np.arange(len(fps))[::-1]
    rates = [c.rate or 0.0 for _, c in fps]
    ax_fp.barh(ys, rates, color=["0.8" if c.n == 0 else "tab:red" for _, c in fps], height=0.6)
    for y, (_, c) in zip(ys, fps, strict=True):
        text = "no scans" if c.rate is None else f"{100 * c.rate:.1f}%  ({c.hits}/{c.n})"
        ax_fp.text((c.rate or 0.0) + 0.01, y, text, va="center", fontsize=9)
    ax_fp.set_yticks(ys, [s.replace("_", " ") for s, _ in fps])
    top = max([0.1, *rates])
    ax_fp.set_xlim(0, min(1.0, top * 1.6) if top < 0.6 else 1.15)
    ax_fp.xaxis.set_major_formatter(PercentFormatter(1.0))
    ax_fp.set_xlabel("scans called a closed door")
    fp = report.false_positives()
    ax_fp.set_title(f"False alarms by scene (overall {_pct(fp.rate)}, n={fp.n})", fontsize=11)
    for side in ("top", "right"):
        ax_fp.spines[side].set_visible(False)
    out = Path(path)
    fig.savefig(out)
    return out
