"""Figures of a report: the detection-rate map that ``rbcdd eval --plot`` draws (matplotlib)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.eval.report import EvalReport
from rbcdd.eval.text import percent
from rbcdd.regions import BAND_EDGES_M, BANDS, REGION_EDGES_DEG, REGIONS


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
    from matplotlib.ticker import PercentFormatter

    cmap = matplotlib.colormaps["RdYlGn"]
    norm = Normalize(0.5, 1.0)
    fig = Figure(figsize=(13.0, 5.6), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.75, 1.0))
    ax = fig.add_subplot(grid[0, 0])
    ax_fp = fig.add_subplot(grid[0, 1])
    _rate_map(ax, report, cmap, norm)
    sm = ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=ax, orientation="horizontal", fraction=0.04, pad=0.01, shrink=0.5)
    cb.set_label("detection rate (50% and below in the darkest red); grey hatched: no scans")
    cb.ax.xaxis.set_major_formatter(PercentFormatter(1.0))
    _false_alarm_bars(ax_fp, report)
    out = Path(path)
    fig.savefig(out)
    return out


def _rate_map(ax: Any, report: EvalReport, cmap: Any, norm: Any) -> None:
    """The half disc in front of the door, each ring sector a Table 2 cell, to scale."""
    from matplotlib.patches import Rectangle, Wedge

    cells = report.table2()
    edges_deg = REGION_EDGES_DEG
    edges_m = BAND_EDGES_M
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
        f"Closed-door detection rate by robot position: overall {percent(d.rate)} (n={d.n}), "
        f"accuracy {percent(report.accuracy)}\nangle from the wall line (90° = straight in front), "
        "distance from the door centre",
        fontsize=11,
    )


def _false_alarm_bars(ax_fp: Any, report: EvalReport) -> None:
    """False alarms by negative state, as horizontal bars."""
    from matplotlib.ticker import PercentFormatter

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
    ax_fp.set_title(f"False alarms by scene (overall {percent(fp.rate)}, n={fp.n})", fontsize=11)
    for side in ("top", "right"):
        ax_fp.spines[side].set_visible(False)


HEATMAP_MIN_RATE = 0.5
"""The colour scale's lower end: a rate below it is as red as it (as in :func:`plot_heatmap`)."""


def heatmap_figure(report: EvalReport) -> Any:
    """A plotly heatmap of the detection rate, angle region (rows) by distance band (columns),
    each cell labelled with its rate and number of scans (the debugger's Failures tab)."""
    try:
        import plotly.graph_objects as go
    except ImportError as exc:  # pragma: no cover - plotly is a dependency
        raise ImportError("the detection-rate heatmap needs plotly: pip install plotly") from exc
    cells = report.table2()
    z = [[cells[(r, b)].rate for b in BANDS] for r in REGIONS]
    text = [
        [
            ("–" if cells[(r, b)].rate is None else f"{100 * (cells[(r, b)].rate or 0):.0f}%")
            + f"<br>n={cells[(r, b)].n}"
            for b in BANDS
        ]
        for r in REGIONS
    ]
    fig = go.Figure(
        go.Heatmap(
            z=z,
            x=[f"{b} m" for b in BANDS],
            y=[f"{r}°" for r in REGIONS],
            text=text,
            texttemplate="%{text}",
            zmin=HEATMAP_MIN_RATE,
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
