"""The failures view: read the JSON of ``rbcdd eval``, draw its detection-rate heatmap, and
list the wrong verdicts so that one click loads the scan behind each.

What ``rbcdd eval --out`` writes (:meth:`rbcdd.evaluate.EvalReport.to_json`) is read as is:
``table2`` a list of ``{"region", "band", "n", "hits", "rate"}`` cells, ``wrong`` a list of
``{"name", "file" (null for a simulated sample), "label", "outcome" ("fn" or "fp"),
"decided_by": {"rule", "check", ...}, "summary"}`` and ``source`` (``kind: "protocol"`` with the
``seed``, ``heading_error_deg`` and ``noise`` that regenerate a sample from its name).

The reader is defensive (the format is young) and also accepts

``table2`` (or ``rates``)
    angle region -> distance band -> rate, as ``{"0-30": {"1.5-2": 0.93, ...}, ...}``, or a
    list of rows ``[{"region": "0-30", "1.5-2": 0.93, ...}, ...]``; a rate is a fraction, a
    percentage (any value above 1 means the table is in percent), or a cell object as below.
``cells``
    ``[{"region": "0-30", "band": "1.5-2", "rate": 0.93, "n": 14, "detected": 13}, ...]``; the
    rate may be given as ``hits / n`` instead (``hits``, ``detected``, ``correct`` or ``tp``).
``wrong`` (or ``failures``, ``errors``)
    ``[{"file": "closed_00012.pcd" | "sample": "closed_00012" | {...} | "name": ...,
    "label": "closed", "predicted": false | "no closed door" | "outcome": "fn",
    "rule": 2 | "decided_by": {...}, "reason" | "summary": "..."}, ...]``; every key is
    optional but one of ``file``, ``sample`` or ``name``.
``protocol`` (optional, else ``source`` when its ``kind`` is "protocol")
    ``{"seed": 0, "heading_error_deg": 0.0, "noise": "kinect"}``, used to regenerate samples.

Anything else is ignored; what cannot be read raises :class:`ReportError` with the reason.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REGIONS = ("0-30", "30-60", "60-120", "120-150", "150-180")
BANDS = ("1.5-2", "2-2.5", "2.5-3", "3-3.5")


class ReportError(ValueError):
    """The evaluation report cannot be read."""


@dataclass(frozen=True)
class WrongVerdict:
    """One scan the detector got wrong.

    Attributes
    ----------
    file : the scan file as the report names it, or None.
    sample : the simulator sample (a name like ``closed_00012`` or a dict), or None.
    label : the ground truth.
    predicted : what the detector said, as text.
    rule : the rule that decided, as text ("" when not given).
    reason : the detector's reason, if given.
    raw : the report's entry as read.
    """

    file: str | None
    sample: str | dict[str, Any] | None
    label: str
    predicted: str
    rule: str
    reason: str
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """A short name: the file's name, or the sample's."""
        if self.file:
            return Path(self.file).name
        if isinstance(self.sample, dict):
            return str(self.sample.get("name") or self.sample.get("index") or "sample")
        return str(self.sample)

    def title(self) -> str:
        """``closed_00012.pcd: closed → no closed door (rule 2)``."""
        rule = f" (rule {self.rule})" if self.rule else ""
        return f"{self.name}: {self.label} → {self.predicted}{rule}"


@dataclass(frozen=True)
class EvalReport:
    """What the failures view shows.

    Attributes
    ----------
    regions, bands : the heatmap's rows and columns.
    rates : (region, band) -> detection rate in [0, 1] (missing cells are absent).
    counts : (region, band) -> number of scans, where given.
    wrong : the wrong verdicts.
    protocol : the report's ``protocol`` object, or {}.
    source : where the report came from.
    """

    def detection_rate(self) -> float | None:
        """All cells together: weighted by their scan counts where given, else the mean."""
        if not self.rates:
            return None
        weights = {k: self.counts.get(k, 1) for k in self.rates}
        total = sum(weights.values())
        if total == 0:
            return None
        return sum(self.rates[k] * w for k, w in weights.items()) / total

    regions: tuple[str, ...]
    bands: tuple[str, ...]
    rates: dict[tuple[str, str], float]
    counts: dict[tuple[str, str], int]
    wrong: tuple[WrongVerdict, ...]
    protocol: dict[str, Any]
    source: str = ""


def _rate(value: Any) -> tuple[float | None, int | None]:
    if isinstance(value, bool) or value is None:
        return None, None
    if isinstance(value, (int, float)):
        return (float(value) if math.isfinite(value) else None), None
    if isinstance(value, dict):
        n = next(
            (value[k] for k in ("n", "total", "count") if isinstance(value.get(k), (int, float))),
            None,
        )
        rate = next((value[k] for k in ("rate", "detection_rate", "value") if k in value), None)
        r, _ = _rate(rate)
        if r is None and n:
            hit = next(
                (value[k] for k in ("detected", "correct", "tp", "hits") if k in value), None
            )
            if isinstance(hit, (int, float)) and not isinstance(hit, bool):
                r = float(hit) / float(n)
        return r, None if n is None else int(n)
    return None, None


def _order(found: list[str], known: tuple[str, ...]) -> tuple[str, ...]:
    first = [k for k in known if k in found]
    return tuple(first + sorted(k for k in found if k not in known))


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "closed door" if value else "no closed door"
    return str(value)


def parse_report(data: Any, source: str = "") -> EvalReport:
    """Read an ``rbcdd eval`` report (already decoded from JSON); see the module doc.

    Raises
    ------
    ReportError : not an object, or neither a rate table nor a list of wrong verdicts.
    """
    if not isinstance(data, dict):
        raise ReportError(
            f"{source or 'report'}: expected a JSON object, got {type(data).__name__}"
        )
    rates: dict[tuple[str, str], float] = {}
    counts: dict[tuple[str, str], int] = {}

    def put(region: Any, band: Any, value: Any) -> None:
        r, n = _rate(value)
        key = (str(region), str(band))
        if n is not None:
            counts[key] = n  # kept without a rate too: an empty cell of the grid
        if r is not None:
            rates[key] = r

    table = data.get("table2", data.get("rates"))
    if isinstance(table, dict):
        for region, row in table.items():
            if isinstance(row, dict):
                for band, value in row.items():
                    put(region, band, value)
    elif isinstance(table, list):
        for row in table:
            if isinstance(row, dict) and "region" in row:
                if "band" in row:
                    put(row["region"], row["band"], row)
                else:
                    for band, value in row.items():
                        if band not in ("region", "total", "Total"):
                            put(row["region"], band, value)
    cells = data.get("cells")
    if isinstance(cells, list):
        for cell in cells:
            if isinstance(cell, dict) and "region" in cell and "band" in cell:
                put(cell["region"], cell["band"], cell)
    elif isinstance(cells, dict):  # "region|band" or "region,band" keys
        for key, value in cells.items():
            parts = str(key).replace("|", ",").split(",")
            if len(parts) == 2:
                put(parts[0].strip(), parts[1].strip(), value)
    # drop total rows/columns some tables carry
    rates = {k: v for k, v in rates.items() if "total" not in (k[0].lower(), k[1].lower())}
    counts = {k: v for k, v in counts.items() if "total" not in (k[0].lower(), k[1].lower())}
    if rates and max(rates.values()) > 1.0 + 1e-9:
        rates = {k: v / 100.0 for k, v in rates.items()}
    wrong_raw: list[Any] = next(
        (data[k] for k in ("wrong", "failures", "errors") if isinstance(data.get(k), list)), []
    )
    wrong = [w for w in (_wrong(item) for item in wrong_raw if isinstance(item, dict)) if w]
    if not rates and not counts and not wrong:
        raise ReportError(
            f"{source or 'report'}: no detection rates ('table2' or 'cells') "
            "and no 'wrong' list found"
        )
    cells_seen = set(rates) | set(counts)
    regions = _order(sorted({k[0] for k in cells_seen}), REGIONS)
    bands = _order(sorted({k[1] for k in cells_seen}), BANDS)
    protocol = data.get("protocol")
    if not isinstance(protocol, dict):
        src = data.get("source")
        protocol = src if isinstance(src, dict) and src.get("kind") == "protocol" else {}
    return EvalReport(regions, bands, rates, counts, tuple(wrong), dict(protocol), source)


_OUTCOME_PREDICTED = {"fn": "no closed door", "fp": "closed door"}


def _wrong(item: dict[str, Any]) -> WrongVerdict | None:
    """One entry of the ``wrong`` list, or None when it names no scan."""
    file = item.get("file") or item.get("path")
    sample = item.get("sample")
    if sample is None and not file and isinstance(item.get("name"), str):
        sample = item["name"]  # a simulated protocol sample: regenerated from its name
    if not file and sample is None:
        return None
    predicted = item.get("predicted", item.get("predicted_closed_door"))
    if predicted is None:
        predicted = _OUTCOME_PREDICTED.get(str(item.get("outcome")), "?")
    raw_decided = item.get("decided_by")
    decided: dict[str, Any] = raw_decided if isinstance(raw_decided, dict) else {}
    rule = item.get("rule", item.get("failed_rule"))
    if rule is None and decided.get("rule") is not None:
        rule = f"{decided['rule']} ({decided.get('check', '')})".replace(" ()", "")
    return WrongVerdict(
        file=str(file) if file else None,
        sample=sample if isinstance(sample, (str, dict)) else str(sample) if sample else None,
        label=_text(item.get("label", item.get("truth", "?"))),
        predicted=_text(predicted) or "?",
        rule=_text(rule),
        reason=_text(item.get("reason", item.get("summary"))),
        raw=item,
    )


def load_report_bytes(content: bytes, source: str) -> EvalReport:
    """Decode and read a report file's bytes.

    Raises
    ------
    ReportError : not UTF-8 JSON, or not a report.
    """
    try:
        data = json.loads(content.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{source}: not a JSON file: {exc}") from None
    return parse_report(data, source)


HEATMAP_MIN_RATE = 0.5  # the colour scale's lower end (a rate below it is as red as it)


def heatmap_figure(report: EvalReport) -> Any:
    """A plotly heatmap of detection rate, angle region (rows) × distance band (columns)."""
    try:
        import plotly.graph_objects as go
    except ImportError as exc:  # pragma: no cover - plotly is a dependency
        raise ImportError("the failures heatmap needs plotly: pip install plotly") from exc
    z = [[report.rates.get((r, b)) for b in report.bands] for r in report.regions]

    def label(r: str, b: str) -> str:
        rate, n = report.rates.get((r, b)), report.counts.get((r, b))
        head = "–" if rate is None else f"{100 * rate:.0f}%"
        return head + ("" if n is None else f"<br>n={n}")

    text = [[label(r, b) for b in report.bands] for r in report.regions]
    fig = go.Figure(
        go.Heatmap(
            z=z,
            x=[f"{b} m" for b in report.bands],
            y=[f"{r}°" for r in report.regions],
            text=text,
            texttemplate="%{text}",
            zmin=HEATMAP_MIN_RATE,  # as `rbcdd eval --plot`: the differences that matter show
            zmax=1.0,
            colorscale="RdYlGn",
            colorbar={"title": "rate", "thickness": 10},
            hovertemplate="%{y} at %{x}: %{z:.0%}<extra></extra>",
        )
    )
    fig.update_layout(
        title="detection rate",
        margin={"l": 60, "r": 10, "t": 30, "b": 40},
        xaxis_title="distance band",
        yaxis_title="angle region",
    )
    return fig


def resolve_file(name: str, roots: list[Path]) -> Path | None:
    """The scan a report names, looked up under each root in turn (as given, then by name).

    Only under ``roots``: a name is never taken relative to the working directory. An absolute
    name or one with ``..`` may still point elsewhere; the caller checks the result with
    :func:`app.sources.contained`.
    """
    p = Path(name)
    for root in roots:
        for candidate in (root / p, root / p.name):
            if candidate.is_file():
                return candidate
    return None
