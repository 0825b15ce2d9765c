"""The rbcdd visual debugger: a viser server that shows how the detector decided.

``serve(source)`` loads a scan (the bundled ``assets/real/office1.pcd`` by default, a file, or
the first of a folder's scans), runs the pipeline on one worker thread and draws every stage
(:mod:`app.layers`), the verdict with a rule-by-rule table per candidate, per-stage timings and
the details of any plane one clicks (:mod:`app.panels`). Every parameter has a control; a
change re-runs the pipeline from the stage it belongs to. Scans come from the bundled samples,
a folder given on the command line (previous / next), a browser upload, the simulator
(scenario tab) or the wrong verdicts of an evaluation report (failures tab).

Everything lives on the server-level GUI and scene, so several browsers see one shared session:
a slider moved in one shows up in all. GUI callbacks only record what was asked for and wake
the worker (:mod:`app.worker`); the worker computes outside ``server.atomic()`` and applies the
newest result in two short atomic blocks: the panels (verdict, tables), then the scene, so
that the browser can show the verdict before it has drawn the 3D frame (see
:meth:`DebuggerApp._show_panels`).

Who may read what: the server binds 127.0.0.1 unless ``--host`` says otherwise (and then warns
that anyone who can reach the port can read the served scans). Every path a client can choose
(a scan in the list, a report's ``file`` entry, an upload written to the temporary folder) goes
through :func:`app.sources.contained`, which refuses anything that resolves outside the served
folder, the bundled ``assets/``, a report given on the command line, or the uploads folder.
Uploads are limited in size (``max_upload_mb``, 64 MB by default), refused as soon as the browser
announces a larger file (:mod:`app.uploads`).

Run it with ``rbcdd app [SCAN | DIR] [--host HOST] [--port PORT] [--max-upload-mb MB]`` or
``python -m app.server``.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import sys
import tempfile
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import viser

from app import panels
from app.failures import (
    FailuresTab,
)
from app.layers import LAYER_TITLES, LAYERS, LEGEND_MARKDOWN, LayerPlan, SceneLayers
from app.markup import md_text
from app.scenario import ScenarioTab
from app.sources import (
    ASSETS_DIR,
    ScanSource,
    contained,
    file_source,
    unique_labels,
)
from app.timeline import LOG_UPLOAD_SUFFIXES, LogSession, TimelineTab, open_session
from app.uploads import MB, UploadLimit, lying_message, too_large_message
from app.viser_compat import wait_sent
from app.worker import Worker
from rbcdd.errors import ParamError, RbcddError, ScanError, StageError
from rbcdd.io import SCAN_SUFFIXES
from rbcdd.params import Params, TrackParams, params_and_tracks, tables_toml, toml_tables
from rbcdd.pipeline import Cancelled, Pipeline, PipelineResult

PIPELINE_CACHE_SIZE = 4
"""Pipelines (with their stage caches) kept for recently shown scans."""

NOTIFY_SECONDS = 10.0
PANELS_LEAD_TIMEOUT_S = 0.05
"""Longest wait for the panels' websocket message to leave before the scene's is queued, s."""
SCENE_GRACE_S = 0.08
"""A result's scene is drawn only if no newer request arrives this soon after its panels, s
(longer than the 50 ms by which viser's client spaces a dragged slider's values)."""
NoticeColor = Literal["red", "orange", "yellow", "green", "blue", "gray"]
DEFAULT_MAX_UPLOAD_MB = 64.0
"""Largest upload accepted by default (scans, parameter files, reports), MB."""


@dataclass(frozen=True)
class Request:
    """What the worker is asked to show: a scan, the parameters, and what caused the request."""

    source: ScanSource
    params: Params
    cause: str


@dataclass(frozen=True)
class Outcome:
    """A computed request, ready to apply.

    Attributes
    ----------
    request : what was asked.
    result : the pipeline's result.
    plan : the layer arrays to assign.
    compute_ms : wall time of loading (if any), the pipeline and the layer planning.
    """

    request: Request
    result: PipelineResult
    plan: LayerPlan
    compute_ms: float


class _LoadError(Exception):
    """A scan source failed to load (wraps the reason)."""

    def __init__(self, source: ScanSource, cause: BaseException) -> None:
        super().__init__(str(cause))
        self.source = source
        self.cause = cause


@dataclass
class Notice:
    """A notification sent to the browsers (kept for the tests)."""

    title: str
    body: str
    color: NoticeColor
    at: float = field(default_factory=time.time)


class DebuggerApp:
    """The session: GUI, scene layers, worker, and the state they share.

    Parameters
    ----------
    server : the viser server.
    scans : the scan list (files) offered with previous / next.
    initial : the scan shown first.
    folder : the folder given on the command line, if any (for resolving report entries).
    eval_report : an ``rbcdd eval`` JSON to show in the failures tab from the start.
    max_upload_mb : largest accepted upload, MB.
    log_session : a robot log to open in the Timeline tab from the start (``initial`` is then
        its first frame).
    roots : what the app may read besides the uploads folder; by default ``folder`` (or, with
        no folder, the first scan's file) and the bundled ``assets/``. Resolved once, here: a
        symlink planted later cannot widen them. A report adds only the files it names
        (:func:`app.failures.report_files`).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scans: Sequence[Path],
        initial: ScanSource,
        folder: Path | None = None,
        eval_report: Path | None = None,
        max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
        roots: Sequence[Path] | None = None,
        log_session: LogSession | None = None,
    ) -> None:
        if not max_upload_mb > 0:
            raise ParamError(f"max_upload_mb must be > 0; got {max_upload_mb}")
        self.server = server
        self.folder = folder
        self.max_upload_bytes = int(max_upload_mb * MB)
        self.notices: list[Notice] = []
        self._lock = threading.RLock()
        self._params = Params()
        self._tracks = TrackParams()  # the door map's, from a parameter file's [tracks]
        self._source = initial
        self._shown: Outcome | None = None
        # the outcome (and plane choice) whose panels are shown but whose scene is not drawn yet
        self._scene_behind: tuple[Outcome, str] | None = None
        self._selected_plane: int | None = None
        self._pipelines: OrderedDict[str, Pipeline] = OrderedDict()
        self._tmp = tempfile.TemporaryDirectory(prefix="rbcdd-app-")
        if roots is None:
            given = folder if folder is not None else (initial.path or ASSETS_DIR)
            roots = [given, ASSETS_DIR]
        self.roots: tuple[Path, ...] = tuple(
            dict.fromkeys(Path(r).resolve() for r in (*roots, Path(self._tmp.name)))
        )
        self._n_uploads = 0
        self._framed_log: str | None = None
        self._sources: dict[str, ScanSource] = {}
        for label, path in unique_labels(scans).items():
            self._sources[label] = file_source(path, label=label, roots=self.roots)
        if initial.entry not in self._sources:
            self._sources = {initial.entry: initial, **self._sources}
        self._source = initial

        server.gui.configure_theme(control_width="large", show_share_button=False)
        server.scene.set_up_direction("+z")
        # image-based lighting and shadow maps cost software-rendered browsers (CI, remote
        # desktops) seconds of start-up and much of each frame; flat role tints need neither
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        panels.keep_slider_keys_off_camera(server)
        self.layers = SceneLayers(server.scene, self._picked)
        self._build_gui()
        self.worker: Worker[Request, Outcome] = Worker(self._compute, self._apply, self._failed)
        self.upload_limit = UploadLimit(server, self.max_upload_bytes, self._upload_refused)
        self.upload_limit.install()
        if eval_report is not None:
            self.failures.load_report(
                eval_report.read_bytes(), str(eval_report), eval_report.parent
            )
        if log_session is not None:
            self.timeline.open(log_session)  # it shows the log's first frame
        else:
            self._submit(f"load {initial.label}")

    # ------------------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.headline = gui.add_markdown(panels.headline_markdown(None, self._source.label))
        self.status = gui.add_markdown("… running")
        tabs = gui.add_tab_group()
        with tabs.add_tab("Verdict"):
            self.verdict_md = gui.add_markdown("")
            with gui.add_folder("Plane details"):
                self.plane_pick = gui.add_dropdown(
                    "plane", ("(no planes)",), hint="or click a plane's surface"
                )
                self.plane_md = gui.add_markdown(
                    "_Click a plane's surface (boxes layer) or pick one above._"
                )
            with gui.add_folder("Timings", expand_by_default=True):
                self.timings_md = gui.add_markdown("")
        self.plane_pick.on_update(lambda _: self._plane_chosen())
        with tabs.add_tab("Parameters"):
            reset = gui.add_button("Reset to defaults")
            save = gui.add_button("Save params (TOML)")
            load = gui.add_upload_button("Load params (TOML)", mime_type=".toml,text/plain")
            self.controls = panels.ParamControls(
                gui, self._params, self._param_changed, self._control_error
            )
        reset.on_click(lambda _: self._reset_params())
        save.on_click(self._save_params)
        load.on_upload(self._load_params)
        with tabs.add_tab("Scene"):
            self.scan_pick = gui.add_dropdown(
                "scan", tuple(self._sources), initial_value=self._source.entry
            )
            prev_b = gui.add_button("◀ previous scan")
            next_b = gui.add_button("next scan ▶")
            self.upload = gui.add_upload_button(
                "Upload scan or log", mime_type=",".join((*SCAN_SUFFIXES, *LOG_UPLOAD_SUFFIXES))
            )
            self.upload_frame = gui.add_dropdown(
                "upload frame",
                ("body", "optical"),
                hint="frame of uploaded files (they have no sidecar)",
            )
            self.scan_md = gui.add_markdown("")
            with gui.add_folder("Layers"):
                self.toggles = {
                    name: gui.add_checkbox(LAYER_TITLES[name], self.layers.visible[name])
                    for name in LAYERS
                }
                self.toggles["labels"] = gui.add_checkbox("box labels", True)
                gui.add_markdown(LEGEND_MARKDOWN)
            with gui.add_folder("Snapshot"):
                snap_viser = gui.add_button("Save scene (.viser)")
                snap_html = gui.add_button("Save scene (HTML)")
        self.scan_pick.on_update(self._scan_chosen)
        prev_b.on_click(lambda _: self._step_scan(-1))
        next_b.on_click(lambda _: self._step_scan(+1))
        self.upload.on_upload(self._scan_uploaded)
        for name, box in self.toggles.items():
            box.on_update(functools.partial(self._toggled, name))
        snap_viser.on_click(lambda e: self._send_snapshot(e, "viser"))
        snap_html.on_click(lambda e: self._send_snapshot(e, "html"))
        self.timeline = TimelineTab(
            self.load_source,
            lambda: self.params,
            self.server,
            tabs.add_tab("Timeline"),
            lambda: self.tracks,
        )
        self.scenario = ScenarioTab(self.load_source, gui, tabs.add_tab("Scenario"))
        self.failures = FailuresTab(self, tabs.add_tab("Failures"))

    # ------------------------------------------------------------------------------ state

    @property
    def params(self) -> Params:
        """The parameters last asked for (what the controls show)."""
        return self._params

    @property
    def tracks(self) -> TrackParams:
        """The door map's parameters (a loaded parameter file's ``[tracks]``, else defaults)."""
        return self._tracks

    @property
    def shown(self) -> Outcome | None:
        """What is on screen."""
        return self._shown

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until the worker has nothing pending or running."""
        return self.worker.wait_idle(timeout)

    def _submit(self, cause: str) -> int:
        with self._lock:
            request = Request(self._source, self._params, cause)
            self.status.content = f"… running ({md_text(cause)})"
            return self.worker.submit(request)

    def set_params(self, params: Params, cause: str, tracks: TrackParams | None = None) -> None:
        """Show ``params`` in the controls and run with them (and build the door map with
        ``tracks``, when given)."""
        with self._lock:
            self._params = params
            if tracks is not None:
                self._tracks = tracks
            self.controls.show(params)
            self._submit(cause)
        self.timeline.params_changed()

    def load_source(self, source: ScanSource) -> None:
        """Show another scan (with the current parameters)."""
        with self._lock:
            self._source = source
            self._submit(f"load {source.label}")

    def notify(self, title: str, body: str, color: NoticeColor = "red") -> None:
        """Show a notification in every connected browser."""
        self.notices.append(Notice(title, body, color))
        for client in self.server.get_clients().values():
            try:
                client.add_notification(title, body, color=color, auto_close_seconds=NOTIFY_SECONDS)
            except Exception:  # a client that just disconnected
                pass

    # ------------------------------------------------------------------------------ callbacks

    def _param_changed(self, dotted: str, value: Any) -> None:
        with self._lock:
            try:
                new = self._params.replace(dotted, value)
            except ParamError as exc:
                self.notify("Invalid parameter", str(exc))
                self.controls.show(self._params)
                return
            except TypeError as exc:
                self.notify("Invalid parameter", f"{dotted}: {exc}")
                self.controls.show(self._params)
                return
            if new == self._params:
                return
            self._params = new
            self._submit(f"{dotted} = {'(the scan’s own)' if value is None else value}")
        self.timeline.params_changed()

    def _control_error(self, spec: panels.ControlSpec, message: str) -> None:
        self.notify("Invalid parameter", message)
        with self._lock:
            self.controls.show(self._params)

    def _reset_params(self) -> None:
        self.set_params(Params(), "reset to defaults", TrackParams())

    def params_toml(self) -> str:
        """The parameter file of what the app runs with: the pipeline's sections and the door
        map's ``[tracks]`` (what ``rbcdd doors --params`` reads)."""
        with self._lock:
            tables = {**self._params.to_dict(), "tracks": dataclasses.asdict(self._tracks)}
        return tables_toml(tables)

    def _save_params(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is not None:
            event.client.send_file_download(
                "rbcdd_params.toml", self.params_toml().encode("utf-8"), save_immediately=True
            )

    def _upload_refused(self, name: str, declared: int, received: int | None = None) -> None:
        name = Path(name).name or "upload"
        if received is None:
            body = too_large_message(name, declared, self.max_upload_bytes)
        elif received > self.max_upload_bytes:
            body = too_large_message(name, received, self.max_upload_bytes)
        else:
            body = lying_message(name, declared, received)
        self.notify("Upload refused", body)

    def too_large(self, f: viser.UploadedFile) -> bool:
        """Refuse (with a notification) an upload over the limit that got through anyway."""
        if len(f.content) <= self.max_upload_bytes:
            return False
        self._upload_refused(Path(f.name or "upload").name, len(f.content))
        return True

    def _load_params(self, event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        if self.too_large(f):
            return
        try:
            source = f.name or "upload"
            params, tracks = params_and_tracks(
                toml_tables(f.content.decode("utf-8"), source), source
            )
        except UnicodeDecodeError:
            self.notify("Cannot load parameters", f"{f.name}: not a UTF-8 text file")
            return
        except ParamError as exc:
            self.notify("Cannot load parameters", str(exc))
            return
        self.set_params(params, f"params from {f.name}", tracks)

    def _toggled(self, name: str, event: viser.GuiEvent[Any]) -> None:
        self.layers.set_visible(name, bool(event.target.value))

    def _scan_chosen(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None:  # set by the app itself (showing what is loaded)
            return
        source = self._sources.get(str(self.scan_pick.value))
        with self._lock:
            if source is None or source.key == self._source.key:
                return
        self.load_source(source)

    def _step_scan(self, step: int) -> None:
        labels = list(self._sources)
        with self._lock:
            current = self._source.entry
        i = labels.index(current) if current in labels else 0
        self.load_source(self._sources[labels[(i + step) % len(labels)]])

    def _scan_uploaded(self, event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        if self.too_large(f):
            return
        name = Path(f.name or "upload").name
        suffix = Path(name).suffix.lower()
        if suffix not in (*SCAN_SUFFIXES, *LOG_UPLOAD_SUFFIXES):
            self.notify(
                "Cannot load upload",
                f"{name}: unsupported file type {suffix or '(none)'}; "
                f"use {', '.join((*SCAN_SUFFIXES, *LOG_UPLOAD_SUFFIXES))}",
            )
            return
        with self._lock:
            self._n_uploads += 1
            n = self._n_uploads
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(name).stem)[:60] or "upload"
        path = contained(Path(self._tmp.name) / f"{n:03d}_{stem}{suffix}", [Path(self._tmp.name)])
        path.write_bytes(f.content)
        label = (
            f"upload: {name}" if f"upload: {name}" not in self._sources else f"upload {n}: {name}"
        )
        if suffix in LOG_UPLOAD_SUFFIXES:
            self.open_log(path, label)
            return
        frame = str(self.upload_frame.value)
        self.load_source(file_source(path, label=label, frame=frame, roots=self.roots))

    def open_log(self, path: Path, label: str) -> None:
        """Open a robot log in the Timeline tab and show its first frame."""
        from rbcdd.io.logs import LogError

        try:
            session = open_session(path, label)
        except LogError as exc:
            self.notify("Cannot open log", f"{label}: {exc}")
            return
        self.timeline.open(session)

    def _picked(self, plane_id: int) -> None:
        """A plane's surface was clicked: select it in the details panel (for every browser)."""
        with self._lock:
            shown = self._shown
        if shown is None:
            return
        choice = next(
            (
                c
                for c in panels.plane_choices(shown.result)
                if panels.plane_from_choice(c) == plane_id
            ),
            None,
        )
        if choice is not None and self.plane_pick.value != choice:
            panels.set_value(self.plane_pick, choice)  # its callback shows the details
        else:
            self._show_plane(plane_id)

    def _plane_chosen(self) -> None:
        pid = panels.plane_from_choice(str(self.plane_pick.value))
        if pid is not None:
            self._show_plane(pid)

    def _show_plane(self, plane_id: int) -> None:
        with self._lock:
            shown = self._shown
            self._selected_plane = plane_id
        if shown is None:
            return
        self.plane_md.content = panels.plane_details_markdown(shown.result, plane_id)
        self.layers.select(plane_id)

    def _send_snapshot(self, event: viser.GuiEvent[Any], kind: str) -> None:
        name, data = self.snapshot(kind)
        if event.client is not None:
            event.client.send_file_download(name, data, save_immediately=True)

    def snapshot(self, kind: str = "viser") -> tuple[str, bytes]:
        """The current scene as a ``.viser`` recording or a standalone HTML page.

        Returns
        -------
        (file name, content).
        """
        shown = self._shown
        stem = "rbcdd_scene"
        if shown is not None:
            word = "closed_door" if shown.result.decision.closed_door else "no_door"
            stem = re.sub(
                r"[^A-Za-z0-9_.-]+", "_", f"{Path(shown.request.source.label).stem}_{word}"
            )
        if kind == "html":
            return f"{stem}.html", self.server.scene.as_html().encode("utf-8")
        return f"{stem}.viser", self.server.get_scene_serializer().serialize()

    # ------------------------------------------------------------------------------ worker side

    def _pipeline_for(self, source: ScanSource) -> Pipeline:
        pipe = self._pipelines.get(source.key)
        if pipe is not None:
            self._pipelines.move_to_end(source.key)
            return pipe
        try:
            scan = source.load()
        except (RbcddError, RuntimeError, ValueError, OSError) as exc:
            raise _LoadError(source, exc) from exc
        pipe = Pipeline(scan)
        self._pipelines[source.key] = pipe
        while len(self._pipelines) > PIPELINE_CACHE_SIZE:
            self._pipelines.popitem(last=False)
        return pipe

    def _compute(self, request: Request, cancelled: Any) -> Outcome:
        t0 = time.perf_counter()
        pipe = self._pipeline_for(request.source)
        if cancelled():
            raise Cancelled("load")
        result = pipe.run(request.params, cancelled=cancelled)
        plan = self.layers.plan(result, request.source.label)
        return Outcome(request, result, plan, (time.perf_counter() - t0) * 1000.0)

    def _apply(self, outcome: Outcome, generation: int) -> bool:
        result, source = outcome.result, outcome.request.source
        label = source.label
        run_note = (
            f"run {generation} · {outcome.request.cause} · {outcome.compute_ms:.0f} ms "
            f"({', '.join(result.recomputed) or 'all cached'})"
        )
        headline = panels.headline_markdown(result, label, run_note)
        verdict = panels.verdict_markdown(result)
        timings = panels.timings_markdown(result)
        scan_info = panels.scan_markdown(result, label)
        choices = panels.plane_choices(result)
        # Held from the check to the end of each drawing step: a request submitted meanwhile
        # (which needs this lock) cannot slip in between, so a superseded result is never
        # shown. Callbacks wait at most one atomic block; atomic() itself takes no lock.
        with self._lock:
            if not self.worker.is_current(generation):
                return False
            previous = self._shown
            self._shown = outcome
            if source.entry not in self._sources:
                self._sources[source.entry] = source
            same_scan = previous is not None and previous.request.source.key == source.key
            # plane ids mean nothing across scans: a new scan starts on its door (or first plane)
            selected = self._selected_plane if same_scan else None
            keep = next((c for c in choices if panels.plane_from_choice(c) == selected), None)
            door = result.decision.doors[0].plane_id if result.decision.doors else None
            choice = keep or next(
                (c for c in choices if panels.plane_from_choice(c) == door), choices[0]
            )
            self._show_panels(outcome, headline, verdict, timings, scan_info)
            self.timeline.shown(source, result.decision.closed_door)
            self.worker.note_applied(generation)
            self._scene_behind = (outcome, choice)
        wait_sent(self.server, PANELS_LEAD_TIMEOUT_S)
        if self.worker.wait_superseded(generation, SCENE_GRACE_S):
            return True  # the newer request's result draws the scene (or _failed does)
        with self._lock:
            if self.worker.is_current(generation) and self._scene_behind is not None:
                self._scene_behind = None
                self._draw_scene(outcome, choice)
        return True

    def _show_panels(
        self,
        outcome: Outcome,
        headline: str,
        verdict: str,
        timings: str,
        scan_info: str,
    ) -> None:
        """Show an outcome's verdict, tables and lists, in one atomic block of their own.

        The scene follows in another (:meth:`_draw_scene`) for two reasons. viser's client
        applies a websocket message that touches only the GUI as soon as it arrives, but holds
        one that touches the scene for its next 3D frame and puts the new text on screen only
        with that frame (``src/messageQueue.ts``: ``enqueueMessages``; ``src/MessageHandler.tsx``:
        ``FrameSynchronizedMessageHandler``); under software WebGL such a frame takes 100-450 ms.
        And while the browser draws one, it neither paints nor takes pointer input, so during a
        drag the scene of a result that a newer request supersedes within ``SCENE_GRACE_S`` is
        not drawn at all.
        """
        result = outcome.result
        with self.server.atomic():
            self.headline.content = headline
            self.verdict_md.content = verdict
            self.timings_md.content = timings
            self.scan_md.content = scan_info
            self.status.content = (
                f"✓ ready · this run {panels.recomputed_ms(result):.0f} ms "
                f"({', '.join(result.recomputed)})"
                if result.recomputed
                else "✓ ready · nothing to recompute"
            )
            if tuple(self.scan_pick.options) != tuple(self._sources):
                self.scan_pick.options = tuple(self._sources)
            if self.scan_pick.value != outcome.request.source.entry:
                panels.set_value(self.scan_pick, outcome.request.source.entry)

    def _draw_scene(self, outcome: Outcome, choice: str) -> None:
        """Draw an outcome's layers and select its plane, in one atomic block.

        The plane picker is set here, not with the panels: a new list of planes can change its
        value, whose callback outlines the plane in the scene, and one scene message in the
        panels' websocket message would hold all of it for the next 3D frame.
        """
        choices = panels.plane_choices(outcome.result)
        with self.server.atomic():
            self.layers.commit(outcome.plan)
            if tuple(self.plane_pick.options) != choices:
                self.plane_pick.options = choices
            if self.plane_pick.value != choice:
                panels.set_value(self.plane_pick, choice)  # its callback shows the details
            else:
                self._plane_chosen()
            key = outcome.request.source.key
            log_frame = key.startswith("log:")
            if log_frame:
                self.timeline.draw(outcome.result)
            elif self.timeline.session is not None:
                self.timeline.hide()
            # the frames of one log keep the view: the scene moves as the robot does
            same_log = log_frame and self._framed_log == key.rsplit(":", 1)[0]
            if outcome.plan.camera is not None and not same_log:
                self._move_cameras(*outcome.plan.camera)
            self._framed_log = key.rsplit(":", 1)[0] if log_frame else None

    def _move_cameras(self, position: Any, look_at: Any) -> None:
        pos = np.asarray(position, dtype=np.float64)
        look = np.asarray(look_at, dtype=np.float64)
        up = np.array([0.0, 0.0, 1.0])
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = pos, look, up
        for client in self.server.get_clients().values():
            try:
                client.camera.up_direction = up
                client.camera.position = pos
                client.camera.look_at = look
            except Exception:  # a client that disconnected while the result was drawn
                pass

    def _failed(self, exc: BaseException, request: Request, generation: int) -> None:
        shown = self._shown
        with self._lock:
            behind, self._scene_behind = self._scene_behind, None
            if behind is not None and behind[0] is shown:
                # the panels show a result whose scene a newer request skipped; that request
                # failed, so no result of it will draw one
                try:
                    self._draw_scene(*behind)
                except Exception:  # reported below with the failure that brought us here
                    traceback.print_exc(file=sys.stderr)
        source = exc.source if isinstance(exc, _LoadError) else request.source
        # A scan that cannot be shown (unreadable, or a stage fails on it) is not kept as the
        # current scan: the screen shows the last good one, and the next change applies to it.
        with self._lock:
            if self._source.key == source.key and shown is not None:
                self._source = shown.request.source
            back = None if shown is None else shown.request.source.entry
        if back is not None and self.scan_pick.value != back:
            panels.set_value(self.scan_pick, back)
        if isinstance(exc, _LoadError):
            self.notify("Cannot load scan", f"{exc.source.label}: {exc.cause}")
            self.status.content = (
                "⚠ could not load that scan; the previous one stays" if shown else "⚠ no scan"
            )
            return
        if isinstance(exc, StageError):
            self.notify(f"Stage '{exc.stage}' failed", f"{request.source.label}: {exc}")
            self.status.content = f"⚠ stage '{exc.stage}' failed; showing the last good result"
            return
        if isinstance(exc, (ParamError, ScanError)):
            self.notify("Cannot run", f"{request.source.label}: {exc}")
            self.status.content = "⚠ cannot run with these settings; showing the last good result"
            return
        traceback.print_exception(exc, file=sys.stderr)
        self.notify("Unexpected error", f"{type(exc).__name__}: {exc}")
        self.status.content = "⚠ unexpected error; showing the last good result"

    def close(self) -> None:
        """Stop the worker and the timeline's pass, remove the uploads' temporary folder."""
        self.worker.stop()
        self.timeline.close()
        self._tmp.cleanup()
