"""The Timeline tab: a robot log, frame by frame.

When the debugger shows a log (a ROS bag or a folder of depth images, from the command line or
an upload), this tab gives its frames a slider, previous / next, play / pause at a rate, and
"change" buttons that jump to the next (or previous) frame where the verdict changes. Each
frame is a scan source like any other: the worker computes it, the panels and the scene show
it, and the last few frames' stage caches are kept.

A **verdict strip** above the controls holds a cell per frame (closed door, no closed door,
failed, not run yet), filled by a pass over the whole log in a process of its own
(:func:`_strip_pass`), so scrubbing stays responsive while it runs; its progress is shown. A
parameter change re-runs the frame on screen at once (the worker) and the strip from the start
(a new pass; the latest wins).

With transforms in the log, the robot's **trajectory** in the fixed frame (``map`` when the
log has it, else ``odom``) is drawn in the scene, in the frame on screen's aligned frame, with
the camera's pose at each frame marked; and the strip's pass is the fusion ``rbcdd doors`` runs
(:func:`rbcdd.doorlog.run_doors`): each frame gets the heading carried by odometry from the
frames before it, and the **door map** (:mod:`app.doors`) shows the tracks once the pass ends.
A frame shown after the pass has reached it is run with the heading the pass gave it, so the
frame on screen and its cell in the strip agree.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.doors import DoorMapPanel
from app.markup import md_text
from app.panels import set_value
from app.sources import ScanSource
from rbcdd.errors import ScanError
from rbcdd.io.logs import FrameQuery, RobotLog
from rbcdd.params import Params, TrackParams

NOT_RUN, NO_DOOR, CLOSED, FAILED = 0, 1, 2, 3
VERDICT_NAMES = {
    NOT_RUN: "not run yet",
    NO_DOOR: "no closed door",
    CLOSED: "closed door",
    FAILED: "failed",
}
VERDICT_COLOURS = {NOT_RUN: "#d0d0d0", NO_DOOR: "#6b8fb3", CLOSED: "#2f9e44", FAILED: "#e03131"}
STRIP_REFRESH_S = 0.5
"""How often the strip is redrawn while its pass runs, seconds."""

STRIP_ASPECT = 0.3
"""The verdict strip's height over its width in the panel (a strip, not a square)."""
MAX_RATE_HZ = 30.0
LOG_UPLOAD_SUFFIXES = (".bag", ".mcap")
"""Robot logs a browser can upload (single files: a ROS1 bag, an MCAP)."""
RESTART_DELAY_S = 1.0
"""The strip's pass restarts this long after the last parameter change (a dragged slider
sends many)."""
FIXED_FRAMES = ("map", "odom")
"""Fixed frames the trajectory is drawn in, the first the log has."""


@dataclass
class LogSession:
    """A log opened in the debugger: which topic, how many frames, and where the robot went.

    Attributes
    ----------
    log : the log.
    topic : its depth topic.
    label : what the GUI calls it.
    key : identifies the log (its path and topic).
    n_frames : frames of the topic (all reachable once indexed).
    options : how the log was opened (the intrinsics of depth images on disk), for the strip's
        pass to open it again.
    fixed_frame : the frame the trajectory is in, or None when the log has no transforms.
    poses : (n_frames, 4, 4) the camera's body frame in ``fixed_frame`` at each frame (NaN
        where unknown), or None.
    """

    log: RobotLog
    topic: str
    label: str
    key: str
    n_frames: int
    options: dict[str, Any] = dataclasses.field(default_factory=dict)
    fixed_frame: str | None = None
    poses: np.ndarray | None = None

    @property
    def trajectory(self) -> np.ndarray | None:
        """(n_frames, 3) camera positions in ``fixed_frame`` (NaN where unknown), or None."""
        return None if self.poses is None else self.poses[:, :3, 3]

    def query(self) -> FrameQuery:
        return FrameQuery(topic=self.topic)

    def source(self, i: int, heading_deg: float | None = None) -> ScanSource:
        """Frame ``i`` as a scan source; ``heading_deg``: the heading carried by odometry to
        it (the strip's pass), given to it as the pass gave it."""

        def load() -> Any:
            frame = self.log.frame(self.topic, i, self.query())
            if frame.scan is None:
                raise ScanError(f"frame {i}: {frame.error}")
            if heading_deg is None or frame.scan.heading_deg is not None:
                return frame.scan
            from rbcdd.doorlog import PRIOR_SOURCE

            note = f"heading {heading_deg:.1f}° carried by odometry from an earlier frame"
            return dataclasses.replace(
                frame.scan,
                heading_deg=heading_deg,
                heading_source=PRIOR_SOURCE,
                notes=(*frame.scan.notes, note),
            )

        carried = "" if heading_deg is None else f":h{heading_deg:.4f}"
        return ScanSource(
            key=f"{self.key}:{i}{carried}",
            label=f"{self.label} #{i}",
            loader=load,
            path=self.log.path,
            listed_as=self.label,
        )

    def pose(self, stamp_ns: int, frame_id: str) -> np.ndarray | None:
        """``T_fixed_body`` (4, 4) of the camera's body frame at ``stamp_ns``, or None."""
        if self.fixed_frame is None:
            return None
        from rbcdd.io.logs import is_optical
        from rbcdd.io.tf import body_pose

        try:
            T = self.log.transforms().lookup(self.fixed_frame, frame_id, stamp_ns, 100_000_000)
        except LookupError:
            return None
        return body_pose(T) if is_optical(frame_id) else T


def open_session(path: Path, label: str | None = None, **options: Any) -> LogSession:
    """Open a log for the debugger: its topic (the only usable one), its index, its
    trajectory when it has transforms.

    Raises
    ------
    rbcdd.io.logs.LogError : not a log, or no single usable depth topic.
    """
    from rbcdd.io.logs import open_log

    log = open_log(path, **options)
    topic = log.depth_topic(None)
    index = log.index(topic)
    session = LogSession(
        log,
        topic,
        label or Path(path).name,
        f"log:{Path(path).resolve()}:{topic}",
        len(index),
        dict(options),
    )
    frames = log.transforms().frames()
    session.fixed_frame = next((f for f in FIXED_FRAMES if f in frames), None)
    times = getattr(index, "times", None)
    if session.fixed_frame is not None and times is not None:
        first = log.frame(topic, 0)
        poses = np.full((len(times), 4, 4), np.nan)
        for i, when in enumerate(times):
            T = session.pose(int(when), first.frame_id)
            if T is not None:
                poses[i] = T
        session.poses = poses
    return session


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix as viser's (w, x, y, z) quaternion."""
    import trimesh.transformations as tf

    M = np.eye(4)
    M[:3, :3] = R
    w, x, y, z = tf.quaternion_from_matrix(M)
    return float(w), float(x), float(y), float(z)


def strip_figure(verdicts: np.ndarray, current: int | None) -> Any:
    """The verdict strip: a cell per frame coloured by its verdict, the current one marked."""
    import plotly.graph_objects as go

    n = len(verdicts)
    levels = sorted(VERDICT_COLOURS)
    scale = []
    for i, level in enumerate(levels):
        scale += [
            [i / len(levels), VERDICT_COLOURS[level]],
            [(i + 1) / len(levels), VERDICT_COLOURS[level]],
        ]
    names = np.array([VERDICT_NAMES[int(v)] for v in verdicts])
    fig = go.Figure(
        go.Heatmap(
            z=[verdicts.astype(float) + 0.5],
            x=np.arange(n),
            zmin=0,
            zmax=len(levels),
            colorscale=scale,
            showscale=False,
            customdata=[names],
            hovertemplate="frame %{x}: %{customdata}<extra></extra>",
        )
    )
    if current is not None:
        fig.add_vline(x=current, line_width=3, line_color="black")
    fig.update_layout(
        margin={"l": 10, "r": 10, "t": 24, "b": 24},
        height=110,
        yaxis={"visible": False},
        xaxis={"title": None, "range": [-0.5, n - 0.5]},
        title={
            "text": "verdicts: green closed door · blue none · red failed · grey not run",
            "font": {"size": 11},
        },
    )
    return fig


def next_change(
    verdicts: np.ndarray, current: int, step: int, shown: int | None = None
) -> int | None:
    """The next frame after ``current`` (``step`` +1) or before it (-1) whose verdict differs
    from the current frame's (``shown`` when the strip has not reached it yet); None if none."""
    here = int(verdicts[current]) if verdicts[current] != NOT_RUN else shown
    if here is None:
        return None
    i = current + step
    while 0 <= i < len(verdicts):
        v = int(verdicts[i])
        if v != NOT_RUN and v != here:
            return i
        i += step
    return None


def _strip_pass(
    path: str,
    options: dict[str, Any],
    topic: str,
    params: Params,
    tracks: TrackParams,
    fixed: str | None,
    out: Any,
    stop: Any,
) -> None:
    """The strip's pass over a log, in a process of its own: ``(index, verdict, carried
    heading or None)`` for each frame into ``out``; with a fixed frame, the door map
    ``("map", doc)`` after the last; then ``None``. Stops when ``stop`` is set."""
    from rbcdd.doorlog import PRIOR_SOURCE, run_doors
    from rbcdd.io.logs import FrameQuery, open_log
    from rbcdd.pipeline import detect
    from rbcdd.stream import FrameResult

    def verdict(report: dict[str, Any] | None) -> int:
        return FAILED if report is None else CLOSED if report["closed_door"] else NO_DOOR

    def sent(r: FrameResult) -> None:
        report = r.report
        carried = None
        if report is not None and report["heading_source"] == PRIOR_SOURCE:
            carried = report["heading_given_deg"]
        out.put((r.frame.index, verdict(report), carried))

    try:
        log = open_log(path, **options)
        if fixed is not None:
            run = run_doors(
                log,
                FrameQuery(topic=topic),
                params,
                fixed=fixed,
                track_params=tracks,
                on_frame=sent,
                stop=stop.is_set,
            )
            if not stop.is_set():
                out.put(("map", run.door_map.to_json()))
            if run.damage is not None:
                out.put(("error", " ".join(str(run.damage).split())[:200]))
            return
        for frame in log.frames(FrameQuery(topic=topic)):
            if stop.is_set():
                return
            if frame.scan is None:
                out.put((frame.index, FAILED, None))
                continue
            try:
                closed = detect(frame.scan, params).decision.closed_door
            except Exception:
                out.put((frame.index, FAILED, None))
                continue
            out.put((frame.index, CLOSED if closed else NO_DOOR, None))
    except Exception as exc:  # the log broke off: the frames before it are in
        out.put(("error", " ".join(str(exc).split())[:200]))
    finally:
        out.put(None)


class TimelineTab:
    """The Timeline tab's controls and the strip's pass.

    Parameters
    ----------
    load_source : shows a scan source (:meth:`app.server.DebuggerApp.load_source`).
    params : the parameters last asked for (the strip runs with them).
    server : the viser server.
    tab : the tab's handle.
    """

    def __init__(
        self,
        load_source: Callable[[ScanSource], None],
        params: Callable[[], Params],
        server: viser.ViserServer,
        tab: viser.GuiTabHandle,
        tracks: Callable[[], TrackParams] = TrackParams,
    ) -> None:
        self._load_source, self._params, self.server, self.tab = load_source, params, server, tab
        self._tracks = tracks
        self.session: LogSession | None = None
        self.verdicts = np.zeros(0, dtype=np.int8)
        self.carried: dict[int, float] = {}
        self.current = 0
        self.shown_verdict: int | None = None
        self._lock = threading.Lock()
        self._pass: tuple[Any, Any, threading.Thread] | None = None
        self._pass_reported: Any = None  # the pass whose last word the progress line holds
        self._playing = threading.Event()
        self._player: threading.Thread | None = None
        self._strip_dirty = False
        self._closed = False
        self._trajectory: Any = None
        self._pose: Any = None
        self._restart: threading.Timer | None = None
        gui = server.gui
        with tab:
            self.info_md = gui.add_markdown(
                "_Open a robot log (a ROS bag or depth images) to step through its frames._"
            )
            # viser's client draws a plot ``aspect`` times as high as it is wide
            self.strip = gui.add_plotly(
                strip_figure(np.zeros(1, np.int8), None), aspect=STRIP_ASPECT, visible=False
            )
            self.progress_md = gui.add_markdown("")
            self.slider = gui.add_slider("frame", 0, 1, 1, 0, disabled=True)
            steps = gui.add_button_group("step", ("◀ prev", "next ▶"))
            changes = gui.add_button_group("change", ("◀ change", "change ▶"))
            self.play = gui.add_button("▶ play")
            self.rate = gui.add_slider("rate (frames/s)", 1.0, MAX_RATE_HZ, 1.0, 5.0)
            self.doors = DoorMapPanel(server, self._set_slider)
        self.slider.on_update(lambda _: self._slid())
        steps.on_click(lambda e: self.step(-1 if e.target.value.startswith("◀") else 1))
        changes.on_click(lambda e: self.jump_change(-1 if e.target.value.startswith("◀") else 1))
        self.play.on_click(lambda _: self.toggle_play())
        self._drawer = threading.Thread(
            target=self._draw_strip_loop, name="rbcdd-strip", daemon=True
        )
        self._drawer.start()

    # ------------------------------------------------------------------------------ opening

    def open(self, session: LogSession) -> None:
        """Show ``session``'s first frame, set the slider to its frames and start the strip."""
        self.stop_play()
        with self._lock:
            old, self.session = self.session, session
            self.verdicts = np.zeros(session.n_frames, dtype=np.int8)
            self.carried = {}
            self.current = 0
        if old is not None and old.key != session.key:
            old.log.close()
        n = max(session.n_frames, 1)
        self.slider.max = max(n - 1, 1)
        self.slider.disabled = session.n_frames <= 1
        set_value(self.slider, 0)
        where = f"; trajectory in `{session.fixed_frame}`" if session.fixed_frame else ""
        self.info_md.content = (
            f"**{md_text(session.label)}**: {session.n_frames} frames of "
            f"{md_text(session.topic)}{where}"
        )
        self.strip.visible = True
        self.restart_strip()
        self.show(0)

    def show(self, i: int) -> None:
        """Show frame ``i``."""
        session = self.session
        if session is None or not 0 <= i < session.n_frames:
            return
        with self._lock:
            self.current = i
            self._strip_dirty = True
            heading = self.carried.get(i)
        self._load_source(session.source(i, heading))

    def _slid(self) -> None:
        i = int(self.slider.value)
        if i != self.current:
            self.show(i)

    def _set_slider(self, i: int) -> None:
        if int(self.slider.value) != i:
            set_value(self.slider, i)  # its callback shows the frame
        else:
            self.show(i)

    def step(self, step: int) -> None:
        """Show the previous (-1) or next (+1) frame."""
        if self.session is not None:
            self._set_slider(min(max(self.current + step, 0), self.session.n_frames - 1))

    def jump_change(self, step: int) -> None:
        """Show the next (+1) or previous (-1) frame whose verdict differs from this one's."""
        with self._lock:
            verdicts, current, shown = self.verdicts.copy(), self.current, self.shown_verdict
        if len(verdicts) == 0:
            return
        target = next_change(verdicts, current, step, shown)
        if target is not None:
            self._set_slider(target)

    # ------------------------------------------------------------------------------ playing

    def toggle_play(self) -> None:
        """Play the frames at the chosen rate from the current one, or pause."""
        if self._playing.is_set():
            self.stop_play()
            return
        self._playing.set()
        self.play.label = "❚❚ pause"
        self._player = threading.Thread(target=self._play_loop, name="rbcdd-play", daemon=True)
        self._player.start()

    def stop_play(self) -> None:
        self._playing.clear()
        with contextlib.suppress(Exception):
            self.play.label = "▶ play"

    def _play_loop(self) -> None:
        while self._playing.is_set() and self.session is not None:
            time.sleep(1.0 / max(float(self.rate.value), 1e-3))
            if self.current >= self.session.n_frames - 1:
                break
            self._set_slider(self.current + 1)
        self.stop_play()

    # ------------------------------------------------------------------------------ the strip

    def params_changed(self) -> None:
        """The parameters changed: restart the strip's pass once they settle."""
        if self.session is None:
            return
        with self._lock:
            if self._restart is not None:
                self._restart.cancel()
            self._restart = threading.Timer(RESTART_DELAY_S, self.restart_strip)
            self._restart.daemon = True
            self._restart.start()

    def strip_complete(self) -> bool:
        """Whether the strip holds every frame's verdict for the current parameters (no pass
        running, none waiting to start)."""
        with self._lock:
            waiting = self._restart is not None and self._restart.is_alive()
            running = self._pass is not None and self._pass[2].is_alive()
            return not waiting and not running and bool((self.verdicts != NOT_RUN).all())

    def hide(self) -> None:
        """Hide the trajectory (a scan that is not a frame of the log is on screen)."""
        if self._trajectory is not None:
            self._trajectory.visible = False
            self._pose.visible = False

    def restart_strip(self) -> None:
        """Start the strip's pass over the log again, with the current parameters."""
        session = self.session
        self._stop_pass()
        if session is None or self._closed:
            return
        with self._lock:
            self.verdicts[:] = NOT_RUN
            self.carried = {}
            self._strip_dirty = True
        self.doors.reset(
            "door map: once the strip's pass ends"
            if session.fixed_frame
            else "no door map: the log has no transforms (map or odom)"
        )
        ctx = multiprocessing.get_context("spawn")
        out, stop = ctx.Queue(), ctx.Event()
        args = (
            str(session.log.path),
            session.options,
            session.topic,
            self._params(),
            self._tracks(),
        )
        proc = ctx.Process(
            target=_strip_pass, args=(*args, session.fixed_frame, out, stop), daemon=True
        )
        proc.start()
        reader = threading.Thread(target=self._collect, args=(out, proc), daemon=True)
        self._pass = (proc, stop, reader)
        reader.start()

    def _collect(self, out: Any, proc: Any) -> None:
        done = 0
        while True:
            try:
                item = out.get(timeout=1.0)
            except queue.Empty:
                if not proc.is_alive():
                    break
                continue
            if item is None:
                break
            if item[0] == "error":
                self.progress_md.content = f"⚠ the strip's pass stopped: {md_text(item[1])}"
                continue
            if item[0] == "map":
                with self._lock:
                    if self._pass is None or self._pass[0] is not proc:
                        return
                    self.doors.set_tracks(item[1])
                    self._strip_dirty = True
                continue
            i, v, heading = item
            with self._lock:
                if self._pass is None or self._pass[0] is not proc:
                    return  # superseded by a newer pass
                if 0 <= i < len(self.verdicts):
                    self.verdicts[i] = v
                    if heading is not None:
                        self.carried[i] = float(heading)
                self._strip_dirty = True
            done += 1
        with self._lock:
            if self._pass is not None and self._pass[0] is proc:
                self._pass_reported = proc
                self.progress_md.content = f"strip: {done} of {len(self.verdicts)} frames"

    def _draw_strip_loop(self) -> None:
        while not self._closed:
            time.sleep(STRIP_REFRESH_S)
            with self._lock:
                if not self._strip_dirty or self.session is None:
                    continue
                self._strip_dirty = False
                verdicts, current, session = self.verdicts.copy(), self.current, self.session
            done = int(np.count_nonzero(verdicts != NOT_RUN))
            with contextlib.suppress(Exception):
                self.strip.figure = strip_figure(verdicts, current)
                if session.poses is not None:
                    pose = session.poses[current] if current < len(session.poses) else None
                    known = pose is not None and bool(np.isfinite(pose).all())
                    self.doors.draw(
                        session.fixed_frame, session.trajectory, pose if known else None
                    )
                self.show_progress(done, len(verdicts))

    def show_progress(self, done: int, n: int) -> None:
        """Show ``done`` of ``n`` frames judged while a pass runs. The strip is drawn from a
        copy of the verdicts, and the pass may have ended while it was: its own last word
        ("strip: n of n frames") then stands, not the count of the copy."""
        with self._lock:
            running = self._pass is not None and self._pass_reported is not self._pass[0]
            if running and done < n:
                self.progress_md.content = f"strip: {done} of {n} frames…"

    def _stop_pass(self) -> None:
        if self._pass is not None:
            proc, stop, _ = self._pass
            stop.set()
            self._pass = None
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()

    # ------------------------------------------------------------------------------ shown

    def shown(self, source: ScanSource, closed_door: bool) -> None:
        """The worker showed ``source``: keep its verdict for "change" before the strip has it."""
        if self.session is not None and source.key.startswith(self.session.key + ":"):
            with self._lock:
                self.shown_verdict = CLOSED if closed_door else NO_DOOR

    def draw(self, result: Any) -> None:
        """Draw the trajectory in the aligned frame of ``result`` (a frame of the log on
        screen), or hide it; call inside the scene's atomic block."""
        session = self.session
        scan = result.scan
        side = scan.sidecar
        T = None
        if session is not None and session.trajectory is not None and "stamp_ns" in side:
            T = session.pose(int(side["stamp_ns"]), str(side.get("frame_id", "")))
        if T is None or session is None or session.trajectory is None:
            self.hide()
            return
        # fixed frame -> body -> aligned
        R_body_fixed = T[:3, :3].T
        pts = (session.trajectory - T[:3, 3]) @ R_body_fixed.T @ result.align.R_aligned_sensor.T
        ok = np.isfinite(pts).all(axis=1)
        seg = np.stack([pts[:-1], pts[1:]], axis=1)[ok[:-1] & ok[1:]].astype(np.float32)
        past = (np.arange(len(pts) - 1) < int(side.get("frame_index", 0)))[ok[:-1] & ok[1:]]
        colours = np.where(past[:, None, None], np.array([120, 120, 120]), np.array([255, 140, 0]))
        colours = np.broadcast_to(colours, seg.shape).astype(np.uint8)
        if self._trajectory is None:
            self._trajectory = self.server.scene.add_line_segments(
                "/timeline/trajectory", seg, colours, thickness=0.03
            )
            self._pose = self.server.scene.add_frame(
                "/timeline/pose", axes_length=0.3, axes_radius=0.015
            )
        else:
            self._trajectory.points = seg
            self._trajectory.colors = colours
        self._trajectory.visible = True
        self._pose.visible = True
        R = result.align.R_aligned_sensor
        self._pose.wxyz = _wxyz(R)
        self._pose.position = (0.0, 0.0, 0.0)

    def close(self) -> None:
        """Stop playing and the strip's pass; close the log."""
        self._closed = True
        self.stop_play()
        if self._restart is not None:
            self._restart.cancel()
        self._stop_pass()
        if self.session is not None:
            self.session.log.close()


__all__ = [
    "CLOSED",
    "FAILED",
    "NOT_RUN",
    "NO_DOOR",
    "LogSession",
    "TimelineTab",
    "next_change",
    "open_session",
    "strip_figure",
]
