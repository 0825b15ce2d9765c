"""Text tables of a report and of a sweep, for people (``rbcdd eval`` and ``rbcdd sweep``)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from rbcdd.eval.report import LEAF_IN_VIEW_M, LEAF_SEEN_MIN_M, Cell, EvalReport
from rbcdd.eval.sweep import SweepResult
from rbcdd.regions import BANDS, FAR_BANDS, REGIONS


def percent(rate: float | None) -> str:
    return "—" if rate is None else f"{100 * rate:.2f}%"


def _interval(cell: Cell) -> str:
    """A rate's Wilson 95% interval, in percent."""
    ci = cell.interval()
    return "—" if ci is None else f"{100 * ci[0]:.2f}-{100 * ci[1]:.2f}%"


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
            rows.append([region if j == 0 else "", band, str(c.n), str(c.hits), percent(c.rate)])
    d = report.detection()
    rows.append(["Total", "", str(d.n), str(d.hits), percent(d.rate)])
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


def _rate_rows(title: str, head: str, cells: Mapping[str, Cell]) -> list[str]:
    rows = [[head, "NOS", "Detected", "Rate"]]
    rows += [[k, str(c.n), str(c.hits), percent(c.rate)] for k, c in cells.items()]
    return [title, *_table(rows, [False, True, True, True]), ""]


def format_field(report: EvalReport) -> list[str]:
    """The extended protocol's tables, each where the scans carry what it counts: detection by
    distance band (when any scan lies beyond 3.5 m; again over the doors with
    :data:`LEAF_IN_VIEW_M` of leaf in view), by sensor height, by heading error, over the doors
    with that much leaf in view; false alarms by sensor height and on niches by kind and
    width."""
    lines: list[str] = []
    bands = report.detection_by_distance_band()
    if any(bands[b].n for b in FAR_BANDS):
        lines += _rate_rows("Closed-door detection by distance band (m)", "Band", bands)
        in_view = report.detection_by_distance_band(LEAF_IN_VIEW_M)
        if any(c.n for c in in_view.values()):
            w, h = LEAF_IN_VIEW_M
            title = f"Closed-door detection by distance band (m), {w:.1f} x {h:.1f} m of leaf seen"
            lines += _rate_rows(title, "Band", in_view)
    heights = report.detection_by_sensor_height()
    if any(c.n for c in heights.values()):
        lines += _rate_rows("Closed-door detection by sensor height (m)", "Height", heights)
    errors = report.detection_by_heading_error()
    if any(c.n for k, c in errors.items() if k != "0-2"):
        lines += _rate_rows(
            "Closed-door detection by reported heading error (|deg|)", "Error", errors
        )
    seen = report.detection_leaf_in_view()
    if seen.n:
        w, h = LEAF_IN_VIEW_M
        lines += [
            f"Closed doors with at least {w:.1f} m x {h:.1f} m of leaf in view: "
            f"{seen.hits} of {seen.n} detected ({percent(seen.rate)})",
            "",
        ]
    by_height = report.false_positive_by_sensor_height()
    if any(c.n for cells in by_height.values() for c in cells.values()):
        names = next(iter(by_height.values())).keys()
        rows = [["State", *names]]
        for state, cells in by_height.items():
            if any(c.n for c in cells.values()):
                rows.append([state, *(f"{c.hits}/{c.n}" if c.n else "—" for c in cells.values())])
        lines += ["False alarms by sensor height (m)", *_table(rows, [False, *[True] * len(names)])]
        lines.append("")
    niches = report.false_positive_niches()
    if niches:
        rows = [["Niche", "NOS", "False alarms", "Rate"]]
        rows += [[k, str(c.n), str(c.hits), percent(c.rate)] for k, c in niches.items()]
        lines += [
            "False alarms on niches by kind and width",
            *_table(rows, [False, True, True, True]),
        ]
        lines.append("")
    return lines


def describe_source(source: Mapping[str, Any]) -> str:
    """A few words saying what was evaluated, from a report's ``source``."""
    kind = source.get("kind")
    limit = f", limit {source['limit']}" if source.get("limit") else ""
    if kind == "protocol":
        err = source.get("heading_error_deg") or 0
        per = source.get("per_negative")
        each = f", {per} per negative state" if per else ""
        words = _field_words(source)
        field = source.get("field") or {}
        if not field.get("heading_error_sd_deg") and field.get("report_heading") is not False:
            words.insert(0, f"heading error ±{err:g}°")  # the uniform draw, when it is the one
        extra = "".join(f", {text}" for text in words)
        return (
            f"protocol seed {source.get('seed')}, {','.join(source.get('states') or [])}"
            f"{each}, {source.get('noise')} noise{extra}{limit}"
        )
    if kind == "files":
        return f"files in {', '.join(map(str, source.get('paths') or []))}{limit}"
    return "scans"


def _field_words(source: Mapping[str, Any]) -> list[str]:
    """The extended protocol's options in a report's ``source``, where not the protocol's."""
    field = source.get("field") or {}
    words = []
    if field.get("distance_m") not in (None, [1.5, 3.5]):
        words.append("distance {}-{} m".format(*field["distance_m"]))
    if field.get("sensor_height_m") not in (None, [0.6, 1.3]):
        words.append("sensor height {}-{} m".format(*field["sensor_height_m"]))
    if field.get("pitch_sd_deg") is not None:
        words.append(f"pitch s.d. {field['pitch_sd_deg']:g}°")
    if field.get("heading_error_sd_deg"):
        words.append(f"heading error s.d. {field['heading_error_sd_deg']:g}°")
    if field.get("handles"):
        words.append("handles")
    if field.get("niche_sizes") not in (None, "protocol"):
        words.append(f"niches of {field['niche_sizes']} size")
    if field.get("report_heading") is False:
        words.append("no heading given")
    return words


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
    partial = (
        f" (interrupted: {c['scans']} of the {report.planned} planned had finished)"
        if report.partial
        else ""
    )
    lines = [
        f"Evaluated {c['scans']} scans ({what}): {c['scored']} scored, {c['failed']} failed; "
        f"{how}{speed}{partial}",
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
            rows.append([span, str(cell.n), str(cell.hits), percent(cell.rate)])
        lines += _table(rows, [False, True, True, True])
        lines += [
            "",
            f"Table 2 over the closed doors with at least {LEAF_SEEN_MIN_M:.2f} m of leaf in view",
            format_grid(report, LEAF_SEEN_MIN_M),
            "",
        ]
    lines += format_field(report)
    lines.append("False positives by negative state")
    rows = [["State", "NOS", "False alarms", "Rate", "95% interval"]]
    for state, cell in report.false_positive_rates().items():
        rows.append([state, str(cell.n), str(cell.hits), percent(cell.rate), _interval(cell)])
    fp = report.false_positives()
    rows.append(["Total", str(fp.n), str(fp.hits), percent(fp.rate), _interval(fp)])
    lines += _table(rows, [False, True, True, True, True])
    ce, se = report.center_error(), report.size_error()
    lines += [
        "",
        f"Accuracy  {percent(report.accuracy)}  ({c['tp'] + c['tn']} of {c['scored']})",
        f"Precision {percent(report.precision)}  ({c['tp']} of {c['tp'] + c['fp']} called closed)",
        f"Recall    {percent(report.recall)}  ({c['tp']} of {c['tp'] + c['fn']} closed doors)",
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
                percent(r.accuracy),
                percent(r.precision),
                percent(r.recall),
                percent(r.false_positives().rate),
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
