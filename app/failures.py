"""The failures view: an ``rbcdd eval`` report's detection-rate heatmap and its wrong verdicts,
each one click away from the scan behind it.

The report is read with the library's own reader (:func:`rbcdd.eval.read_report`), in the one
format ``rbcdd eval --out`` writes. A wrong verdict of the simulated protocol is regenerated
from its name and the report's ``source`` (seed, heading error, noise); one of a folder of
files is opened from where the report names it, looked up under the folder the report was
loaded from, then the served folders. Only the files a report names are served from its folder,
never the folder's other files (:func:`report_files`).
"""

from __future__ import annotations

import functools
import threading
from pathlib import Path
from typing import Any, Protocol

import viser

from app.markup import md_text
from app.scenario import protocol_sample_scan
from app.sources import ASSETS_DIR, OutsideFolderError, ScanSource, contained, file_source
from rbcdd.errors import ReportError
from rbcdd.eval import EvalRecord, EvalReport, heatmap_figure, read_report
from rbcdd.io import sidecar_path

MAX_WRONG_SHOWN = 100
"""Wrong verdicts listed as buttons (the rest are counted)."""


def predicted_text(record: EvalRecord) -> str:
    """What the detector said: "closed door" or "no closed door"."""
    return "closed door" if record.predicted_closed else "no closed door"


def label_text(record: EvalRecord) -> str:
    """The ground truth's label ("closed", "wall", ...)."""
    t = record.truth
    if t is None:
        return "?"
    return t.label or ("closed" if t.closed else "no closed door")


def wrong_title(record: EvalRecord) -> str:
    """``closed_00012: closed → no closed door (rule 2, between_walls)``."""
    d = record.decided_by
    rule = f" (rule {d.rule}, {d.check})" if d is not None and d.rule is not None else ""
    return f"{record.name}: {label_text(record)} → {predicted_text(record)}{rule}"


def protocol_of(report: EvalReport) -> dict[str, Any]:
    """The settings that regenerate a protocol sample (``seed``, ``heading_error_deg``,
    ``noise``), or {} for a report of files."""
    src = report.source
    if src.get("kind") != "protocol":
        return {}
    return {k: src[k] for k in ("seed", "heading_error_deg", "noise") if k in src}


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


def report_files(report: EvalReport, folder: Path) -> tuple[Path, ...]:
    """The scan files (and their sidecars) a report names that lie in ``folder`` or below it,
    resolved: what loading the report from that folder lets the app read, and nothing else."""
    root = folder.resolve()
    out: list[Path] = []
    for r in report.wrong:
        if not r.file:
            continue
        found = resolve_file(r.file, [root])
        if found is None:
            continue
        path = found.resolve()
        if path.is_relative_to(root):
            out.append(path)
            side = sidecar_path(path)
            if side.is_file() and side.resolve().is_relative_to(root):
                out.append(side.resolve())
    return tuple(dict.fromkeys(out))


class Host(Protocol):
    """What a tab needs of the debugger session (:class:`app.server.DebuggerApp`)."""

    server: viser.ViserServer
    folder: Path | None
    roots: tuple[Path, ...]

    def notify(self, title: str, body: str, color: Any = "red") -> None: ...

    def load_source(self, source: ScanSource) -> None: ...

    def too_large(self, f: viser.UploadedFile) -> bool: ...


class FailuresTab:
    """The Failures tab: load a report (upload, or ``rbcdd app --eval``), see its heatmap and
    wrong verdicts, and open one.

    Parameters
    ----------
    host : the session.
    tab : the tab's handle, in which the controls are built.
    """

    def __init__(self, host: Host, tab: viser.GuiTabHandle) -> None:
        self.host = host
        self.tab = tab
        self._lock = threading.Lock()
        self.report: EvalReport | None = None
        self.report_dir: Path | None = None
        self.report_files: tuple[Path, ...] = ()
        self.plotly: viser.GuiPlotlyHandle | None = None
        self.buttons: list[viser.GuiButtonHandle] = []
        gui = host.server.gui
        with tab:
            upload = gui.add_upload_button(
                "Load eval report (JSON)", mime_type=".json,application/json"
            )
            self.summary_md = gui.add_markdown("_Load the JSON that `rbcdd eval` writes._")
            self.wrong_folder = gui.add_folder("Wrong verdicts")
        upload.on_upload(self._uploaded)

    def _uploaded(self, event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        if self.host.too_large(f):
            return
        self.load_report(f.content, Path(f.name or "report.json").name, None)

    def load_report(self, content: bytes, name: str, folder: Path | None) -> None:
        """Show the report in ``content``; ``folder`` (where it was read from, None for an
        upload) is searched for the scan files it names, which alone become readable."""
        try:
            report = read_report(content, name)
        except ReportError as exc:
            self.host.notify("Cannot read evaluation report", str(exc))
            return
        files = report_files(report, folder) if folder is not None else ()
        with self._lock:
            self.report, self.report_dir, self.report_files = report, folder, files
        gui = self.host.server.gui
        d = report.detection()
        wrong = report.wrong
        self.summary_md.content = (
            f"**{md_text(name)}**: {len(report.records)} scans"
            + ("" if d.rate is None else f", detection rate {d.rate:.1%} ({d.hits} of {d.n})")
            + (
                f", {len(wrong)} wrong verdicts (click one to load it)"
                if wrong
                else ", no wrong verdicts"
            )
            + (f"; the first {MAX_WRONG_SHOWN} are listed" if len(wrong) > MAX_WRONG_SHOWN else "")
        )
        if d.n:
            fig = heatmap_figure(report)
            if self.plotly is None:
                with self.tab:
                    order = (self.summary_md.order + self.wrong_folder.order) / 2
                    self.plotly = gui.add_plotly(fig, aspect=1.2, order=order)
            else:
                self.plotly.figure = fig
            self.plotly.visible = True
        elif self.plotly is not None:
            self.plotly.visible = False
        for b in self.buttons:
            b.remove()
        self.buttons = []
        with self.wrong_folder:
            for w in wrong[:MAX_WRONG_SHOWN]:
                summary = w.decided_by.describe() if w.decided_by else None
                b = gui.add_button(wrong_title(w), hint=summary)
                b.on_click(functools.partial(self.open_wrong, w))
                self.buttons.append(b)

    def open_wrong(self, w: EvalRecord, event: Any = None) -> None:
        """Load the scan behind a wrong verdict: its file, or its regenerated sample."""
        with self._lock:
            report, report_dir, allowed = self.report, self.report_dir, self.report_files
        host = self.host
        label = f"{w.name} ({label_text(w)} → {predicted_text(w)})"
        if w.file:
            roots = [r for r in (report_dir, host.folder, ASSETS_DIR) if r is not None]
            path = resolve_file(w.file, roots)
            readable = (*host.roots, *allowed)
            try:
                if path is None:
                    raise OutsideFolderError(w.file)
                contained(path, readable)
            except OutsideFolderError:
                # the same words whether the file is missing or outside: a client learns
                # nothing of what exists on the server, nor where it keeps its folders
                host.notify(
                    "Cannot open scan",
                    f"{Path(w.file).name}: not among the scans this debugger serves",
                )
                return
            host.load_source(file_source(path, label=label, roots=readable))
            return
        protocol = protocol_of(report) if report is not None else {}
        name = w.name
        host.load_source(
            ScanSource(
                key=f"sample:{name}:{sorted(protocol.items())!r}",
                label=label,
                loader=lambda: protocol_sample_scan(name, protocol),
            )
        )
