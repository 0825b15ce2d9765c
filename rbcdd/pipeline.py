"""The stage graph with a cache, and the JSON report of a run.

``Pipeline(scan).run(params)`` runs align -> normals -> segment -> planes -> extents -> rules.
Each stage depends only on its own parameter section and on the stages before it, so a re-run
with changed parameters recomputes from the first stage whose section changed and reuses
everything before it (the browser app's sliders rely on this). Each stage's wall time is kept.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rbcdd.align import AlignResult, align
from rbcdd.errors import RbcddError, StageError
from rbcdd.extents import SIDES, ExtentsResult, measure_extents
from rbcdd.normals import NormalsResult, estimate_normals
from rbcdd.params import Params
from rbcdd.planes import PlanesResult, fit_planes
from rbcdd.rules import Decision, decide
from rbcdd.scan import Scan
from rbcdd.segment import SegmentResult, segment_planes

STAGES = ("align", "normals", "segment", "planes", "extents", "rules")
"""Stage names in pipeline order; each is also the name of its parameter section."""


class Cancelled(Exception):
    """Raised inside :meth:`Pipeline.run` when its ``cancelled`` callback says so."""


@dataclass(frozen=True)
class PipelineResult:
    """Every stage's result of one run, with timings.

    Attributes
    ----------
    timings_ms : stage -> wall time in milliseconds when it was computed (a reused stage
        keeps the time it took), plus ``total``.
    recomputed : the stages this run computed (the others came from the cache).
    """

    scan: Scan
    params: Params
    align: AlignResult
    normals: NormalsResult
    segments: SegmentResult
    planes: PlanesResult
    extents: ExtentsResult
    decision: Decision
    timings_ms: dict[str, float]
    recomputed: tuple[str, ...]


def _run_stage(name: str, inputs: dict[str, Any], params: Params, scan: Scan) -> Any:
    if name == "align":
        return align(scan.points, scan.heading_deg, scan.heading_source, params.align)
    if name == "normals":
        return estimate_normals(inputs["align"].points, params.normals)
    if name == "segment":
        return segment_planes(inputs["normals"], params.segment)
    if name == "planes":
        return fit_planes(inputs["normals"], inputs["segment"], params.planes)
    if name == "extents":
        return measure_extents(inputs["normals"], inputs["planes"], params.extents)
    return decide(inputs["normals"], inputs["planes"], inputs["extents"], params.rules)


class Pipeline:
    """Runs the stages on one scan, caching each stage's result by its parameters.

    Thread-safe: concurrent :meth:`run` calls are serialised.
    """

    def __init__(self, scan: Scan) -> None:
        self.scan = scan
        self._cache: dict[str, tuple[tuple[Any, ...], Any, float]] = {}
        self._lock = threading.Lock()

    def run(
        self, params: Params | None = None, cancelled: Callable[[], bool] | None = None
    ) -> PipelineResult:
        """Run (or reuse) every stage for ``params``.

        Parameters
        ----------
        params : all parameters; defaults are the method's.
        cancelled : polled between stages; when it returns True the run stops with
            :class:`Cancelled` (the cache keeps what was computed).

        Raises
        ------
        StageError : a stage failed; ``.stage`` names it.
        """
        params = params or Params()
        with self._lock:
            inputs: dict[str, Any] = {}
            timings: dict[str, float] = {}
            recomputed: list[str] = []
            key: tuple[Any, ...] = ()
            for name in STAGES:
                key = (*key, getattr(params, name))
                cached = self._cache.get(name)
                if cached is not None and cached[0] == key:
                    inputs[name], timings[name] = cached[1], cached[2]
                    continue
                if cancelled is not None and cancelled():
                    raise Cancelled(name)
                t0 = time.perf_counter()
                try:
                    result = _run_stage(name, inputs, params, self.scan)
                except RbcddError:
                    raise
                except Exception as exc:  # a stage bug or numerical failure: name the stage
                    raise StageError(name, f"{type(exc).__name__}: {exc}") from exc
                ms = (time.perf_counter() - t0) * 1000.0
                self._cache[name] = (key, result, ms)
                inputs[name], timings[name] = result, ms
                recomputed.append(name)
            timings["total"] = sum(timings[s] for s in STAGES)
            return PipelineResult(
                self.scan,
                params,
                inputs["align"],
                inputs["normals"],
                inputs["segment"],
                inputs["planes"],
                inputs["extents"],
                inputs["rules"],
                timings,
                tuple(recomputed),
            )


def detect(scan: Scan, params: Params | None = None) -> PipelineResult:
    """Run the whole pipeline once on ``scan``."""
    return Pipeline(scan).run(params)


def _num(v: float) -> float | None:
    return round(float(v), 4) if math.isfinite(v) else None


def aligned_to_source(result: PipelineResult, xyz_aligned: np.ndarray) -> np.ndarray:
    """Aligned-frame coordinates back to the input's own frame (body or optical)."""
    body = np.asarray(xyz_aligned, dtype=np.float64) @ result.align.R_aligned_sensor
    return result.scan.body_to_source(body)


def to_json(result: PipelineResult, file: str | None = None) -> dict[str, Any]:
    """The ``rbcdd detect --json`` object of ``docs/conventions.md``."""
    d = result.decision
    doors = []
    normals = {p.id: p.normal for p in result.planes.planes}
    for c in d.doors:
        center = aligned_to_source(result, c.center_aligned)
        # a direction, not a point: the rotation alone (the frame's origin is the sensor's)
        normal = aligned_to_source(result, normals[c.plane_id])
        doors.append(
            {
                "center_sensor": [round(float(v), 4) for v in center],
                "normal_sensor": [round(float(v), 4) for v in normal],
                "width_m": round(c.width_m, 4),
                "height_m": round(c.height_m, 4),
                "clipped": {s: bool(c.clipped.get(s, False)) for s in SIDES},
                "plane_id": c.plane_id,
                "width_interval_m": [_num(v) for v in c.width_interval],
                "height_interval_m": [_num(v) for v in c.height_interval],
            }
        )
    a = result.align
    return {
        "file": file if file is not None else (result.scan.path or "<array>"),
        "closed_door": d.closed_door,
        "doors": doors,
        "heading_deg": round(a.heading_deg, 3),
        "heading_source": a.heading_source,
        "heading_given_deg": None if a.heading_given_deg is None else round(a.heading_given_deg, 3),
        "heading_refinement_deg": round(a.heading_refinement_deg, 3),
        "heading_choice": a.heading_choice,
        "heading_reason": a.heading_reason,
        "tilt_deg": round(a.tilt_deg, 3),
        "reason": d.reason,
        "rules": [
            {
                "plane_id": c.plane_id,
                "is_door": c.is_door,
                "checks": [k.to_json() for k in c.checks],
            }
            for c in d.candidates
        ],
        "n_planes": len(result.planes.planes),
        "timings_ms": {k: round(v, 2) for k, v in result.timings_ms.items()},
        "notes": [*result.scan.notes, *a.notes],
    }
