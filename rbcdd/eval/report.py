"""The evaluation report: every record of a run and the metrics computed from them.

:func:`evaluate` runs a dataset on an executor and returns an :class:`EvalReport`: the method's
Table 2 (detection rate by angle region and distance band), false-positive rates by negative
state, accuracy, precision, recall, centre and size errors, per-stage timings and every wrong
verdict with the rule that decided it. :meth:`EvalReport.to_json` is what ``rbcdd eval --out``
writes and :meth:`EvalReport.from_json` (or :func:`read_report`) reads it back: one format,
``rbcdd-eval/1``, for the command line, the library and the debugger.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ParamError, ReportError
from rbcdd.eval.dataset import NEGATIVE_STATES, EvalTask, Truth
from rbcdd.eval.executors import Interrupted, Progress, run_tasks
from rbcdd.eval.records import EvalRecord, round_or_none
from rbcdd.params import Params
from rbcdd.regions import (
    BANDS,
    DISTANCE_BANDS,
    HEADING_ERROR_BANDS,
    REGIONS,
    SENSOR_HEIGHT_BANDS,
    distance_band_of,
    heading_error_band_of,
    sensor_height_band_of,
)

TIMING_ORDER = ("load", "align", "normals", "segment", "planes", "extents", "rules", "total")
"""Timing keys in report order: ``load`` is reading the file or simulating the sample."""

REPORT_FORMAT = "rbcdd-eval/1"
"""Value of the ``format`` key of :meth:`EvalReport.to_json`."""

LEAF_SEEN_EDGES_M = (0.0, 0.1, 0.2, 0.35, 0.5, 0.7)
"""Bins of the closed-door detection by how much of the leaf's width came back (the last one
open above), metres: a simulated scan's ``leaf_seen_width_m``."""

LEAF_SEEN_MIN_M = 0.2
"""The report's second Table 2 counts only closed doors with at least this much leaf in view."""

LEAF_IN_VIEW_M = (0.6, 1.2)
"""(width, height), metres: a closed door counts as "in view" when at least this much of its
leaf came back (a simulated scan's ``leaf_seen_width_m`` and ``leaf_seen_height_m``)."""

NICHE_WIDTH_CLASSES = (("narrow", 0.0, 0.6), ("door-wide", 0.6, 1.4), ("wide", 1.4, math.inf))
"""Niche widths the false-alarm table tells apart, metres: ``(name, from, to)``."""


def _leaf_in_view(t: Truth, least_m: tuple[float, float]) -> bool:
    """Is a scan known to show at least ``least_m`` (width, height, metres) of the leaf?"""
    return (
        t.leaf_seen_m is not None
        and t.leaf_seen_height_m is not None
        and t.leaf_seen_m >= least_m[0]
        and t.leaf_seen_height_m >= least_m[1]
    )


@dataclass(frozen=True)
class Cell:
    """One cell of a rate table: ``hits`` of ``n`` scans."""

    n: int
    hits: int

    @property
    def rate(self) -> float | None:
        """``hits / n``, None when there are no scans."""
        return self.hits / self.n if self.n else None

    def interval(self, z: float = 1.96) -> tuple[float, float] | None:
        """Wilson score interval of the rate (``z`` 1.96: 95%), None when there are no scans.

        A rate of a few hits in a few hundred scans is uncertain by as much as it is large:
        1 false alarm in 352 scans is 0.28%, with a 95% interval of 0.05-1.59%."""
        if not self.n:
            return None
        p, n, z2 = self.hits / self.n, self.n, z * z
        centre = (p + z2 / (2 * n)) / (1 + z2 / n)
        half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
        return max(0.0, centre - half), min(1.0, centre + half)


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
    planned : how many scans the run was to evaluate, when it was interrupted before the end
        (the report is then ``partial``); None for a complete run.
    """

    records: tuple[EvalRecord, ...]
    params: Params = field(default_factory=Params)
    source: dict[str, Any] = field(default_factory=dict)
    executor: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None
    planned: int | None = None

    @property
    def partial(self) -> bool:
        """True when the run was interrupted: the records are those that had finished."""
        return self.planned is not None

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

    def _closed(self) -> list[tuple[Truth, bool]]:
        """Every scored closed-door scan's truth and whether it was found."""
        return [
            (r.truth, bool(r.predicted_closed))
            for r in self.scored
            if r.truth is not None and r.truth.closed
        ]

    def detection_by_distance_band(
        self, least_m: tuple[float, float] | None = None
    ) -> dict[str, Cell]:
        """Closed-door detection by distance band, the protocol's and beyond
        (:data:`rbcdd.regions.DISTANCE_BANDS`), every band present; with ``least_m`` (width,
        height, metres), over the scans known to show at least that much of the leaf."""
        closed = self._closed()
        if least_m is not None:
            closed = [(t, found) for t, found in closed if _leaf_in_view(t, least_m)]
        return _by_band(closed, lambda t: distance_band_of(t.distance_m), DISTANCE_BANDS)

    def detection_by_sensor_height(self) -> dict[str, Cell]:
        """Closed-door detection by the sensor's height (:data:`SENSOR_HEIGHT_BANDS`)."""
        return _by_band(
            self._closed(), lambda t: sensor_height_band_of(t.sensor_height_m), SENSOR_HEIGHT_BANDS
        )

    def detection_by_heading_error(self) -> dict[str, Cell]:
        """Closed-door detection by how far the reported heading was off
        (:data:`HEADING_ERROR_BANDS`); scans without a reported heading are not counted."""
        return _by_band(
            self._closed(),
            lambda t: heading_error_band_of(t.heading_error_deg),
            HEADING_ERROR_BANDS,
        )

    def detection_leaf_in_view(self, least_m: tuple[float, float] = LEAF_IN_VIEW_M) -> Cell:
        """Closed-door detection over the scans known to show at least ``least_m`` (width,
        height, metres) of the leaf."""
        hits = [found for t, found in self._closed() if _leaf_in_view(t, least_m)]
        return Cell(len(hits), sum(hits))

    def false_positive_by_sensor_height(self) -> dict[str, dict[str, Cell]]:
        """False alarms by negative state, then by the sensor's height band."""
        out: dict[str, dict[str, Cell]] = {}
        for state in self.false_positive_rates():
            rows = [
                (r.truth, bool(r.predicted_closed))
                for r in self.scored
                if r.truth is not None
                and not r.truth.closed
                and (r.truth.label or "unlabelled") == state
            ]
            out[state] = _by_band(
                rows, lambda t: sensor_height_band_of(t.sensor_height_m), SENSOR_HEIGHT_BANDS
            )
        return out

    def false_positive_niches(self) -> dict[str, Cell]:
        """False alarms on niches by kind (``niche``, or ``shelf recess`` with boards) and width
        class (:data:`NICHE_WIDTH_CLASSES`), e.g. ``"shelf recess, door-wide"``."""
        rows: dict[str, list[int]] = {}
        for r in self.scored:
            t = r.truth
            if t is None or t.closed or t.label != "niche" or t.niche_width_m is None:
                continue
            kind = "shelf recess" if t.niche_shelves else "niche"
            width = next(n for n, lo, hi in NICHE_WIDTH_CLASSES if lo <= t.niche_width_m < hi)
            c = rows.setdefault(f"{kind}, {width}", [0, 0])
            c[0] += 1
            c[1] += int(bool(r.predicted_closed))
        return {k: Cell(n, h) for k, (n, h) in sorted(rows.items())}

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

        Keys: ``format``, ``partial`` (interrupted before the end) and ``scans_planned``,
        ``source``, ``executor``, ``wall_time_s``, ``scans_per_s``,
        ``params``, ``counts``, ``accuracy``, ``precision``, ``recall``, ``detection``,
        ``table2``, ``detection_by_leaf_seen`` and ``table2_leaf_seen`` (simulated scans that
        say how much leaf came back; empty and null otherwise), ``detection_by_distance_band``
        (the protocol's bands and beyond), ``detection_by_sensor_height``,
        ``detection_by_heading_error``, ``detection_leaf_in_view`` (:data:`LEAF_IN_VIEW_M`),
        ``false_positive``, ``false_positive_by_sensor_height``, ``false_positive_niches``,
        ``false_positive_rates``, ``center_error_m``, ``size_error_m``, ``timings_ms``,
        ``wrong``, ``failed`` and (unless left out) ``records``. Rates are fractions in
        [0, 1], or null when nothing was counted.
        """

        def cell(c: Cell) -> dict[str, Any]:
            return {"n": c.n, "hits": c.hits, "rate": round_or_none(c.rate)}

        def stats(s: Mapping[str, Any]) -> dict[str, Any]:
            return {k: (v if k == "n" else round_or_none(v)) for k, v in s.items()}

        out: dict[str, Any] = {
            "format": REPORT_FORMAT,
            "partial": self.partial,
            "scans_planned": self.planned if self.partial else len(self.records),
            "source": self.source,
            "executor": self.executor,
            "wall_time_s": round_or_none(self.wall_time_s, 3),
            "scans_per_s": round_or_none(self.throughput, 3),
            "params": self.params.to_dict(),
            "counts": self.counts(),
            "accuracy": round_or_none(self.accuracy),
            "precision": round_or_none(self.precision),
            "recall": round_or_none(self.recall),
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
            "detection_by_distance_band": [
                {"band": b, **cell(c)} for b, c in self.detection_by_distance_band().items()
            ],
            "detection_by_sensor_height": [
                {"band": b, **cell(c)} for b, c in self.detection_by_sensor_height().items()
            ],
            "detection_by_heading_error": [
                {"band": b, **cell(c)} for b, c in self.detection_by_heading_error().items()
            ],
            "detection_leaf_in_view": {
                "min_width_m": LEAF_IN_VIEW_M[0],
                "min_height_m": LEAF_IN_VIEW_M[1],
                **cell(self.detection_leaf_in_view()),
            },
            "false_positive": cell(self.false_positives()),
            "false_positive_by_sensor_height": {
                s: [{"band": b, **cell(c)} for b, c in bands.items()]
                for s, bands in self.false_positive_by_sensor_height().items()
            },
            "false_positive_niches": [
                {"kind": k, **cell(c)} for k, c in self.false_positive_niches().items()
            ],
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
        ReportError : not a report of this format, without records, or with a malformed one.
        """
        if not isinstance(data, Mapping) or data.get("format") != REPORT_FORMAT:
            raise ReportError(f"not an rbcdd evaluation report (format {REPORT_FORMAT!r})")
        records = data.get("records")
        if records is None:
            raise ReportError("the report has no records (written with include_records=False)")
        if not isinstance(records, list):
            raise ReportError("the report's records must be a list")
        out = []
        for i, r in enumerate(records):
            try:
                out.append(EvalRecord.from_json(r))
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise ReportError(
                    f"record {i} is malformed ({type(exc).__name__}: {exc})"
                ) from None
        try:
            params = Params.from_dict(data.get("params") or {})
        except ParamError as exc:
            raise ReportError(f"the report's params: {exc}") from None
        source, executor = data.get("source") or {}, data.get("executor") or {}
        wall = data.get("wall_time_s")
        if not isinstance(source, Mapping) or not isinstance(executor, Mapping):
            raise ReportError("the report's source and executor must be objects")
        if wall is not None and (isinstance(wall, bool) or not isinstance(wall, (int, float))):
            raise ReportError(f"the report's wall_time_s must be a number; got {wall!r}")
        planned = data.get("scans_planned") if data.get("partial") is True else None
        if planned is not None and (isinstance(planned, bool) or not isinstance(planned, int)):
            raise ReportError(f"the report's scans_planned must be a whole number; got {planned!r}")
        return cls(
            records=tuple(out),
            params=params,
            source=dict(source),
            executor=dict(executor),
            wall_time_s=wall,
            planned=planned,
        )


def _by_band(
    rows: Sequence[tuple[Truth, bool]], band_of: Any, bands: Sequence[str]
) -> dict[str, Cell]:
    """``rows`` (truth, hit) counted by ``band_of(truth)`` into ``bands`` (every band present;
    rows in no band are not counted)."""
    cells = {b: [0, 0] for b in bands}
    for t, hit in rows:
        band = band_of(t)
        if band in cells:
            cells[band][0] += 1
            cells[band][1] += int(hit)
    return {b: Cell(n, h) for b, (n, h) in cells.items()}


def read_report(content: bytes | str | Path, name: str | None = None) -> EvalReport:
    """Read a report that ``rbcdd eval --out`` wrote: a file's path, or its bytes.

    Parameters
    ----------
    content : the file (a path) or its content (bytes, or text).
    name : what to call it in messages (the path's name by default).

    Raises
    ------
    ReportError : the file cannot be read, is not UTF-8 JSON, or is not a report; the message
        starts with ``name``.
    """
    if isinstance(content, Path):
        name = name or content.name
        try:
            content = content.read_bytes()
        except OSError as exc:
            raise ReportError(f"{name}: cannot read: {exc.strerror or exc}") from None
    name = name or "report"
    try:
        text = content.decode("utf-8") if isinstance(content, bytes) else content
        data = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{name}: not a JSON file: {exc}") from None
    except RecursionError:
        raise ReportError(f"{name}: nested too deeply to be a report") from None
    try:
        return EvalReport.from_json(data)
    except ReportError as exc:
        raise ReportError(f"{name}: {exc}") from None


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

    def report(rows: list[list[EvalRecord]], planned: int | None = None) -> EvalReport:
        return EvalReport(
            records=tuple(r[0] for r in rows),
            params=params,
            source=dict(source or {}),
            executor=executor_info(workers, dask_address, len(tasks)),
            wall_time_s=time.perf_counter() - t0,
            planned=planned,
        )

    try:
        rows = run_tasks(
            tasks,
            [params],
            workers=workers,
            dask_address=dask_address,
            progress=progress,
            chunk_size=chunk_size,
        )
    except Interrupted as stop:
        raise EvaluationInterrupted(report(stop.finished, stop.planned)) from None
    return report(rows)


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped :func:`evaluate`; ``report`` holds the scans that had finished (its
    ``partial`` is True)."""

    def __init__(self, report: EvalReport) -> None:
        super().__init__(f"{len(report.records)} of {report.planned} scans finished")
        self.report = report


def executor_info(workers: int, dask_address: str | None, n: int) -> dict[str, Any]:
    if dask_address is not None:
        return {"kind": "dask", "workers": None, "address": dask_address}
    if workers == 1 or n <= 1:
        return {"kind": "serial", "workers": 1, "address": None}
    return {"kind": "processes", "workers": min(workers, n), "address": None}
