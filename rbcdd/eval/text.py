"""Text tables of a report and of a sweep, for people (``rbcdd eval`` and ``rbcdd sweep``)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from rbcdd.eval.report import LEAF_SEEN_MIN_M, EvalReport
from rbcdd.eval.sweep import SweepResult
from rbcdd.regions import BANDS, REGIONS


def percent(rate: float | None) -> str:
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
    lines.append("False positives by negative state")
    rows = [["State", "NOS", "False alarms", "Rate"]]
    for state, cell in report.false_positive_rates().items():
        rows.append([state, str(cell.n), str(cell.hits), percent(cell.rate)])
    fp = report.false_positives()
    rows.append(["Total", str(fp.n), str(fp.hits), percent(fp.rate)])
    lines += _table(rows, [False, True, True, True])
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
