"""Scoring door tracks and frame verdicts on simulated drives (``rbcdd eval`` on a folder of
drives written by ``rbcdd generate drive``).

Each drive's sidecar (``drive.json`` beside ``drive.bag``, or beside the ROS2 bag folder
``drive/``) holds the truth: every wall module's state and its door's centre in the ``map``
frame, and for every camera frame the width of each door leaf (or niche back) that returned.
A drive is run twice: with the heading carried by odometry (the door tracks come from this run)
and with each frame's heading estimated from its own scan.

Door level, in the ``map`` frame:

- a closed door is **in view** in a frame when at least :data:`IN_VIEW_SHARE` of its leaf's width
  returned; the closed doors in view in at least :data:`MIN_FRAMES_IN_VIEW` frames are the ones
  that must be tracked and called closed;
- a track **belongs** to the module whose stretch of wall holds its position (within
  :data:`ACROSS_M` of the wall's face); its centre error is its distance from the door's;
- a **false closed track** is a closed track on a module that holds no closed door, or a second
  closed track on one that does; they are counted per 100 m of driving;
- open and half-open doors, niches and plain walls must have no closed track.

Frame level, per run: a frame is **positive** when a closed door is in view (as above), and
**negative** when no closed door's leaf returned at all; frames that see a closed door's leaf
only in part are neither. The detection rate is over the positive frames, the false-alarm rate
over the negative ones.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.params import Params

IN_VIEW_SHARE = 0.5
"""The share of a leaf's width that must return for the door to be in a frame's view."""
MIN_FRAMES_IN_VIEW = 5
"""A closed door in view in at least this many frames must be tracked and called closed."""
ACROSS_M = 0.5
"""How far from a module's face a track may lie and still belong to it, metres."""
MODES = ("carried", "estimated")
"""The two runs of a drive: heading carried by odometry, heading estimated per frame."""


def drive_sidecar(path: Path) -> Path:
    """Where a drive's truth lies: ``d.json`` beside ``d.bag`` or beside the folder ``d/``."""
    return (
        path.with_suffix(".json") if path.suffix == ".bag" else path.with_name(path.name + ".json")
    )


def is_drive(path: Path) -> bool:
    """Whether ``path`` is a bag with a drive's truth beside it."""
    from rbcdd.io.bag import is_bag

    side = drive_sidecar(path)
    if not (is_bag(path) and side.is_file()):
        return False
    try:
        with side.open(encoding="utf-8") as f:
            return bool(json.load(f).get("kind") == "drive")
    except (OSError, ValueError, AttributeError):
        return False


def find_drives(paths: Iterable[str | Path]) -> list[Path]:
    """The drives among ``paths``: each path that is one, and those inside each folder given
    (sorted)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if is_drive(p):
            out.append(p)
        elif p.is_dir():
            out.extend(q for q in sorted(p.iterdir()) if is_drive(q))
    return out


@dataclass(frozen=True)
class FrameCounts:
    """One run's frame-level counts and heading errors."""

    positives: int
    detected: int
    negatives: int
    false_alarms: int
    failed: int
    heading_errors_deg: tuple[float, ...]

    def to_json(self) -> dict[str, Any]:
        h = np.asarray(self.heading_errors_deg)
        return {
            "positives": self.positives,
            "detected": self.detected,
            "detection_rate": _rate(self.detected, self.positives),
            "negatives": self.negatives,
            "false_alarms": self.false_alarms,
            "false_alarm_rate": _rate(self.false_alarms, self.negatives),
            "failed": self.failed,
            "heading_error_median_deg": _stat(np.median, h),
            "heading_error_p95_deg": _stat(lambda a: np.percentile(a, 95), h),
            "heading_error_max_deg": _stat(np.max, h),
        }


def _rate(k: int, n: int) -> float | None:
    return round(k / n, 6) if n else None


def _stat(f: Callable[[np.ndarray], Any], a: np.ndarray) -> float | None:
    return round(float(f(a)), 4) if a.size else None


def _wall_error(a: float, b: float) -> float:
    """The difference of two headings of the walls (which repeat every 90°), degrees."""
    return abs((a - b + 45.0) % 90.0 - 45.0)


def frame_counts(truth: dict[str, Any], results: Sequence[Any]) -> FrameCounts:
    """Score one run's frame results against the drive's truth frames (matched by stamp)."""
    widths = {str(d["index"]): d.get("width_m") for d in truth["doors"] if d["state"] == "closed"}
    by_stamp = {int(f["stamp_ns"]): f for f in truth["frames"]}
    pos = det = neg = fa = failed = 0
    errors: list[float] = []
    for r in results:
        f = by_stamp.get(int(r.frame.stamp_ns))
        if f is None:
            continue
        if r.report is None:
            failed += 1
            continue
        errors.append(_wall_error(float(r.report["heading_deg"]), float(f["heading_deg"])))
        seen = {k: v for k, v in f["leaf_seen_m"].items() if k in widths}
        found = bool(r.report["closed_door"])
        if any(v >= IN_VIEW_SHARE * float(widths[k]) for k, v in seen.items()):
            pos, det = pos + 1, det + found
        elif not seen:
            neg, fa = neg + 1, fa + found
    return FrameCounts(pos, det, neg, fa, failed, tuple(errors))


def _module_of(truth: dict[str, Any], position: Sequence[float]) -> dict[str, Any] | None:
    """The module whose stretch of wall holds a track's position (map frame), or None."""
    x, y = float(position[0]), float(position[1])
    for d in truth["doors"]:
        lo, hi = d["module_y_range_m"]
        if lo <= y < hi and abs(x - float(d["center_map_m"][0])) <= ACROSS_M:
            return d
    return None


def door_outcomes(truth: dict[str, Any], tracks: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Door-level outcomes of one drive: each module's tracks and what they say."""
    in_view: dict[str, int] = {}
    widths = {str(d["index"]): d.get("width_m") for d in truth["doors"] if d["state"] == "closed"}
    for f in truth["frames"]:
        for k, v in f["leaf_seen_m"].items():
            if k in widths and v >= IN_VIEW_SHARE * float(widths[k]):
                in_view[k] = in_view.get(k, 0) + 1
    owned: dict[int, list[dict[str, Any]]] = {}
    stray = 0
    for t in tracks:
        m = _module_of(truth, t["position_m"])
        if m is None:
            stray += t["state"] == "closed"
        else:
            owned.setdefault(int(m["index"]), []).append(t)
    modules = []
    false_closed = stray
    for d in truth["doors"]:
        mine = owned.get(int(d["index"]), [])
        closed = [t for t in mine if t["state"] == "closed"]
        entry: dict[str, Any] = {
            "index": d["index"],
            "state": d["state"],
            "tracks": len(mine),
            "closed_tracks": len(closed),
        }
        if d["state"] == "closed":
            entry["frames_in_view"] = in_view.get(str(d["index"]), 0)
            false_closed += max(0, len(closed) - 1)
            if mine:
                best = min(
                    closed or mine,
                    key=lambda t: _distance(t["position_m"], d["center_map_m"]),
                )
                entry["centre_error_m"] = round(_distance(best["position_m"], d["center_map_m"]), 4)
                if d.get("width_m") is not None:
                    entry["width_error_m"] = round(abs(best["width_m"] - d["width_m"]), 4)
        else:
            false_closed += len(closed)
        modules.append(entry)
    return {"modules": modules, "false_closed_tracks": false_closed, "stray_closed_tracks": stray}


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float)))


def score_drive(
    path: Path,
    params: Params,
    track_params: Any = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run one drive both ways and score it: ``{"drive", "path_length_m", "tracks", "doors",
    "frames": {mode: counts}}``.

    Raises
    ------
    ScanError : the drive's truth cannot be read; the log's errors as :func:`run_doors` raises
        them (a log damaged part-way is scored on the frames before the damage, and says so).
    """
    from rbcdd.doorlog import run_doors
    from rbcdd.io.logs import FrameQuery, open_log

    try:
        truth = json.loads(drive_sidecar(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ScanError(f"{path}: cannot read the drive's truth: {exc}") from None
    out: dict[str, Any] = {
        "drive": str(path),
        "seed": truth.get("seed"),
        "path_length_m": float(truth["path_length_m"]),
        "odom_drift_deg": truth.get("odom_drift_deg"),
        "frames": {},
    }
    frames = len(truth["frames"])
    for k, mode in enumerate(MODES):

        def step(done: int, _: int, k: int = k) -> None:
            if progress is not None:
                progress(k * frames + done, len(MODES) * frames)

        log = open_log(path)
        try:
            run = run_doors(
                log,
                FrameQuery(),
                params,
                fixed="map",
                track_params=track_params,
                workers=workers,
                carry_heading=mode == "carried",
                progress=step,
            )
        finally:
            log.close()
        out["frames"][mode] = frame_counts(truth, run.results).to_json()
        if run.damage is not None:
            out.setdefault("damage", {})[mode] = str(run.damage)
        if mode == "carried":
            tracks = run.door_map.to_json()["doors"]
            out["tracks"] = tracks
            out["doors"] = door_outcomes(truth, tracks)
    return out


def summarize(drives: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The door-level and frame-level figures over scored drives."""
    length = sum(d["path_length_m"] for d in drives)
    modules = [m for d in drives for m in d["doors"]["modules"]]
    must = [
        m for m in modules if m["state"] == "closed" and m["frames_in_view"] >= MIN_FRAMES_IN_VIEW
    ]
    closed_ok = [m for m in must if m["closed_tracks"] > 0]
    errors = [m["centre_error_m"] for m in closed_ok if "centre_error_m" in m]
    width_errors = [m["width_error_m"] for m in closed_ok if "width_error_m" in m]
    false_closed = sum(d["doors"]["false_closed_tracks"] for d in drives)
    others: dict[str, dict[str, int]] = {}
    for m in modules:
        if m["state"] != "closed":
            o = others.setdefault(m["state"], {"modules": 0, "called_closed": 0})
            o["modules"] += 1
            o["called_closed"] += m["closed_tracks"] > 0
    frames = {}
    for mode in MODES:
        keys = ("positives", "detected", "negatives", "false_alarms", "failed")
        tot = {k: sum(d["frames"][mode][k] for d in drives) for k in keys}
        tot["detection_rate"] = _rate(tot["detected"], tot["positives"])
        tot["false_alarm_rate"] = _rate(tot["false_alarms"], tot["negatives"])
        med = [d["frames"][mode]["heading_error_median_deg"] for d in drives]
        worst = [d["frames"][mode]["heading_error_max_deg"] for d in drives]
        tot["heading_error_max_deg"] = max((w for w in worst if w is not None), default=None)
        tot["heading_error_median_of_drives_deg"] = _stat(
            np.median, np.asarray([m for m in med if m is not None])
        )
        frames[mode] = tot
    return {
        "drives": len(drives),
        "path_length_m": round(length, 2),
        "closed_doors_in_view": len(must),
        "closed_doors_tracked_closed": len(closed_ok),
        "closed_door_rate": _rate(len(closed_ok), len(must)),
        "centre_error_median_m": _stat(np.median, np.asarray(errors)),
        "centre_error_max_m": _stat(np.max, np.asarray(errors)),
        "width_error_median_m": _stat(np.median, np.asarray(width_errors)),
        "false_closed_tracks": false_closed,
        "false_closed_per_100m": round(100.0 * false_closed / length, 4) if length else None,
        "not_doors_called_closed": others,
        "frames": frames,
    }


def evaluate_drives(
    paths: Sequence[Path],
    params: Params,
    track_params: Any = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Score every drive; ``{"kind": "drives", "summary": ..., "drives": [...]}``.
    ``progress(done, total)`` counts frames, two runs each."""
    sizes = []
    for path in paths:
        try:
            truth = json.loads(drive_sidecar(path).read_text(encoding="utf-8"))
            sizes.append(len(truth["frames"]) * len(MODES))
        except (OSError, ValueError, KeyError, TypeError):
            sizes.append(0)
    total, base = sum(sizes), 0
    scored = []
    for path, size in zip(paths, sizes, strict=True):

        def step(done: int, _: int, base: int = base) -> None:
            if progress is not None:
                progress(min(base + done, total), total)

        scored.append(score_drive(path, params, track_params, workers, step))
        base += size
    return {"kind": "drives", "summary": summarize(scored), "drives": scored}


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}%"


def _cm(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f} cm"


def format_drives(report: dict[str, Any]) -> str:
    """The drive report's tables as text."""
    s = report["summary"]
    lines = [
        f"{s['drives']} drives, {s['path_length_m']:.0f} m of driving",
        "",
        "Door level (tracks in map, heading carried by odometry)",
        f"  closed doors in view >= {MIN_FRAMES_IN_VIEW} frames, tracked and called closed: "
        f"{s['closed_doors_tracked_closed']}/{s['closed_doors_in_view']} "
        f"({_pct(s['closed_door_rate'])})",
        f"  their centre's error: median {_cm(s['centre_error_median_m'])}, "
        f"largest {_cm(s['centre_error_max_m'])}; width error median "
        f"{_cm(s['width_error_median_m'])}",
        f"  false closed-door tracks: {s['false_closed_tracks']} "
        f"({s['false_closed_per_100m']} per 100 m)",
    ]
    for state, o in sorted(s["not_doors_called_closed"].items()):
        lines.append(f"  {state}: {o['called_closed']} of {o['modules']} called closed")
    lines += ["", "Frame level", f"  {'heading':<10} {'detection':>22} {'false alarms':>20}"]
    for mode in MODES:
        f = s["frames"][mode]
        lines.append(
            f"  {mode:<10} {f['detected']:>6}/{f['positives']:<6} {_pct(f['detection_rate']):>8}"
            f" {f['false_alarms']:>5}/{f['negatives']:<6} {_pct(f['false_alarm_rate']):>7}"
            f"   heading error: worst {f['heading_error_max_deg']}°"
        )
    return "\n".join(lines)
