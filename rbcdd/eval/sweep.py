"""Parameter sweeps: evaluate every combination of a grid of parameter values.

Each scan's cached stages are re-used across combinations: only the stages from the first
changed section are recomputed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rbcdd.errors import ParamError
from rbcdd.eval.dataset import EvalTask
from rbcdd.eval.executors import Progress, run_tasks
from rbcdd.eval.records import round_or_none
from rbcdd.eval.report import EvalReport, executor_info
from rbcdd.params import STAGE_PARAMS, Params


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
                    "accuracy": round_or_none(r.accuracy),
                    "precision": round_or_none(r.precision),
                    "recall": round_or_none(r.recall),
                    "false_positive_rate": round_or_none(r.false_positives().rate),
                    "center_error_median_m": round_or_none(r.center_error()["median"]),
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
            "wall_time_s": round_or_none(self.wall_time_s, 3),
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
    executor = executor_info(workers, dask_address, len(tasks))
    entries = tuple(
        SweepEntry(
            assignment, EvalReport(tuple(r[j] for r in rows), p, dict(source or {}), executor, wall)
        )
        for j, (assignment, p) in enumerate(combos)
    )
    return SweepResult(
        {k: tuple(v) for k, v in grid.items()}, entries, base, dict(source or {}), executor, wall
    )
