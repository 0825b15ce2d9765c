"""What the rules stage returns: each :class:`Check`, each :class:`Candidate` with its checks,
the scan's :class:`Decision`, and a size check's :class:`SizeCheck`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

ROLES = ("door", "door_candidate", "wall", "frame", "floor", "rejected")


@dataclass(frozen=True)
class Check:
    """One rule's outcome for one candidate."""

    rule: int
    name: str
    value: float | None
    threshold: float | tuple[float, float]
    passed: bool
    margin: float | None
    unit: str
    detail: str = ""

    def to_json(self) -> dict[str, object]:
        return {
            "rule": self.rule,
            "name": self.name,
            "value": _round(self.value),
            "threshold": list(self.threshold)
            if isinstance(self.threshold, tuple)
            else self.threshold,
            "passed": bool(self.passed),
            "margin": _round(self.margin),
            "unit": self.unit,
            "detail": self.detail,
        }


def _round(v: float | None) -> float | None:
    """JSON-safe: ``None`` for a missing or unbounded value (JSON has no infinity)."""
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), 4)


@dataclass(frozen=True)
class Candidate:
    """A plane evaluated as a door, with every rule's check."""

    plane_id: int
    checks: tuple[Check, ...]
    wall_left: int | None
    wall_right: int | None
    width_interval: tuple[float, float]
    height_interval: tuple[float, float]
    width_m: float
    height_m: float
    center_aligned: np.ndarray
    clipped: dict[str, bool] = field(default_factory=dict)

    @property
    def is_door(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def n_passed(self) -> int:
        return sum(c.passed for c in self.checks)

    def first_failure(self) -> Check | None:
        return next((c for c in self.checks if not c.passed), None)

    def size_text(self, brief: bool = False, times: str = "x") -> str:
        """``0.92 m x 2.00 m``; a size whose edge was clipped is the nominal one brought into
        the interval of sizes consistent with what was seen, and says so:
        ``0.90 m x 2.00 m (estimated: width in 0.86-1.22 m, height 1.56 m or more)``, or
        ``brief``, ``0.90 m x 2.00 m (estimated)``. ``times`` is the sign between the two."""
        est = []
        for name, (lo, hi) in (("width", self.width_interval), ("height", self.height_interval)):
            if not math.isfinite(hi):
                est.append(f"{name} {lo:.2f} m or more")
            elif hi - lo > 0.005:
                est.append(f"{name} in {lo:.2f}-{hi:.2f} m")
        text = f"{self.width_m:.2f} m {times} {self.height_m:.2f} m"
        if not est:
            return text
        return f"{text} (estimated)" if brief else f"{text} (estimated: {', '.join(est)})"


@dataclass(frozen=True)
class Decision:
    """The verdict.

    Attributes
    ----------
    closed_door : whether any candidate passed every rule.
    doors : the candidates that did.
    candidates : every candidate, best first.
    roles : plane id -> one of :data:`ROLES`.
    reason : one sentence saying why the verdict is what it is.
    """

    closed_door: bool
    doors: tuple[Candidate, ...]
    candidates: tuple[Candidate, ...]
    roles: dict[int, str]
    reason: str


class SizeCheck(NamedTuple):
    """Rule 4's check of a size, and the interval of sizes consistent with what was seen that
    it judged (m; ``lo == hi`` when both edges were seen, ``hi`` infinite when unbounded)."""

    check: Check
    interval: tuple[float, float]
