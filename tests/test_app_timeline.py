"""The debugger on a robot log: the Timeline tab's slider, steps, "change" jumps and verdict
strip, in-process and in a real browser (Debian's chromium through Playwright).

The log is a simulated drive past a closed door and then plain wall (12 frames, half a second
apart), so its verdicts change once: closed door for the first frames, none once the door is
behind the robot."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.main import AppHandle, serve
from app.panels import set_value
from app.timeline import CLOSED, NO_DOOR, NOT_RUN, _strip_pass, next_change, strip_figure
from rbcdd.params import Params, TrackParams
from rbcdd.synth.drive import random_drive
from rbcdd.synth.record import write_drive

N_FRAMES = 12


@pytest.fixture(scope="module")
def drive_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    drive = random_drive(2, 3, camera_rate_hz=2.0, states=("closed", "wall", "wall"))
    return write_drive(tmp_path_factory.mktemp("timeline") / "past_a_door", drive, frames=N_FRAMES)


@pytest.fixture(scope="module")
def app(drive_bag: Path) -> Iterator[AppHandle]:
    handle = serve(str(drive_bag), port=0, block=False)
    assert handle.app.wait_idle(60)
    yield handle
    handle.stop()


def strip_done(handle: AppHandle, timeout: float = 120.0) -> np.ndarray:
    deadline = time.monotonic() + timeout
    tl = handle.app.timeline
    while time.monotonic() < deadline:
        if tl.strip_complete():
            return tl.verdicts.copy()
        time.sleep(0.2)
    raise AssertionError(f"the strip did not finish: {tl.verdicts}")


def shows_frame(page: Any, i: int) -> None:
    """Wait until the headline names frame ``i`` of the log."""
    page.wait_for_function(
        "n => [...document.querySelectorAll('h3')].some(h => h.parentElement.innerText"
        ".includes('past_a_door.bag #' + n + ' '))",
        arg=str(i),
        timeout=45_000,
    )


def test_next_change_finds_the_frame_where_the_verdict_changes() -> None:
    v = np.array([CLOSED, CLOSED, NOT_RUN, CLOSED, NO_DOOR, NO_DOOR], dtype=np.int8)
    assert next_change(v, 0, 1) == 4 and next_change(v, 5, -1) == 3
    assert next_change(v, 4, 1) is None
    assert next_change(v, 2, 1, shown=CLOSED) == 4, "an unrun frame uses the verdict shown"
    fig = strip_figure(v, 3)
    assert len(fig.data[0].z[0]) == 6 and fig.layout.shapes[0].x0 == 3


def test_the_log_opens_on_its_first_frame_with_its_trajectory(app: AppHandle) -> None:
    tl = app.app.timeline
    assert tl.session is not None and tl.session.n_frames == N_FRAMES
    assert tl.session.fixed_frame == "map"
    assert tl.session.trajectory is not None and np.isfinite(tl.session.trajectory).all()
    shown = app.app.shown
    assert shown is not None and shown.request.source.label.endswith("#0")
    assert tl._trajectory is not None and tl._trajectory.visible
    # a line a few centimetres wide (viser's thickness is in metres): a wider ribbon through
    # the camera's position fills the browser's screen and stalls its software renderer
    assert tl._trajectory.thickness <= 0.05
    # the verdict strip is wider than tall (viser draws a plot `aspect` times its width high)
    assert tl.strip.visible and tl.strip.aspect < 1
    assert "past_a_door.bag #0" not in app.app.scan_pick.options, "frames stay off the scan list"


def test_a_strip_drawn_from_a_stale_copy_leaves_the_passs_last_word(app: AppHandle) -> None:
    # the strip is drawn from a copy of the verdicts taken before the last one came in; the
    # pass ends and says "12 of 12" while it is drawn, and the drawing's count must not
    # overwrite that with "11 of 12 frames…" (nothing would correct it: the strip is then done)
    strip_done(app)
    tl = app.app.timeline
    final = f"strip: {N_FRAMES} of {N_FRAMES} frames"
    deadline = time.monotonic() + 30
    while tl.progress_md.content != final and time.monotonic() < deadline:
        time.sleep(0.1)
    assert tl.progress_md.content == final
    tl.show_progress(N_FRAMES - 1, N_FRAMES)
    assert tl.progress_md.content == final


def test_the_strip_fills_and_change_jumps_to_where_the_verdict_changes(app: AppHandle) -> None:
    verdicts = strip_done(app)
    assert set(verdicts.tolist()) == {CLOSED, NO_DOOR}
    tl = app.app.timeline
    tl.show(0)
    assert app.app.wait_idle(60)
    tl.jump_change(1)
    assert app.app.wait_idle(60)
    first_other = int(np.flatnonzero(verdicts != verdicts[0])[0])
    assert tl.current == first_other
    shown = app.app.shown
    assert shown is not None
    assert shown.result.decision.closed_door == bool(verdicts[first_other] == CLOSED)
    tl.step(-1)
    assert app.app.wait_idle(60) and tl.current == first_other - 1


def test_the_door_map_shows_the_tracks_and_a_track_jumps_to_its_best_frame(
    app: AppHandle,
) -> None:
    from app.doors import map_figure, track_label

    strip_done(app)
    tl = app.app.timeline
    deadline = time.monotonic() + 30
    while not tl.doors.tracks and time.monotonic() < deadline:
        time.sleep(0.2)
    (track,) = [t for t in tl.doors.tracks if t["state"] == "closed"]
    assert "1 closed" in tl.doors.status.content
    assert track_label(track) in tl.doors.pick.options
    assert set(tl.carried) <= set(range(N_FRAMES))
    assert tl.carried, "the pass carried the heading by odometry to later frames"
    fig = map_figure("map", tl.session.trajectory, None, tl.doors.tracks)
    names = [d.name for d in fig.data]
    assert names[0] == "trajectory" and f"#{track['id']}" in names
    set_value(tl.doors.pick, track_label(track))
    assert app.app.wait_idle(60)
    assert tl.current == track["best_frame"]
    shown = app.app.shown
    assert shown is not None and shown.result.decision.closed_door
    assert shown.result.align.heading_source == "odometry" or tl.current not in tl.carried


def test_a_parameter_change_reruns_the_frame_and_the_strip(app: AppHandle) -> None:
    strip_done(app)
    tl = app.app.timeline
    app.app.set_params(app.app.params.replace("rules.min_door_points", 100_000), "no candidates")
    assert app.app.wait_idle(60)
    shown = app.app.shown
    assert shown is not None and not shown.result.decision.closed_door
    time.sleep(1.5)  # the strip restarts once the parameters settle
    assert (strip_done(app) == NO_DOOR).all()
    from rbcdd.params import Params

    app.app.set_params(Params(), "reset")
    assert app.app.wait_idle(60)
    tl.show(0)
    assert app.app.wait_idle(60)


@pytest.mark.browser
@pytest.mark.slow
def test_scrubbing_a_bag_in_the_browser(browser: Any, app: AppHandle) -> None:
    from test_app_browser import control, headline, open_tab, wait_text

    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.set_default_timeout(45_000)
    try:
        page.goto(app.url)
        page.locator("h3", has_text="Verdict:").first.wait_for()
        verdicts = strip_done(app)
        open_tab(page, "Timeline")
        wait_text(page, f"strip: {N_FRAMES} of {N_FRAMES} frames")
        assert page.locator(".js-plotly-plot").count() >= 1, "the verdict strip is drawn"
        first = headline(page)
        assert "#0" in first
        page.get_by_role("button", name="change ▶").click()
        target = int(np.flatnonzero(verdicts != verdicts[0])[0])
        shows_frame(page, target)
        after = headline(page)
        word = "CLOSED DOOR" if verdicts[target] == CLOSED else "no closed door"
        assert f"Verdict: {word}" in after and after != first
        page.get_by_role("button", name="◀ prev").click()
        shows_frame(page, target - 1)
        # the door map: its closed track, chosen in the dropdown, shows its best frame
        from app.doors import track_label

        wait_text(page, "door map: 1 track")
        (track,) = [t for t in app.app.timeline.doors.tracks if t["state"] == "closed"]
        control(page, "door track").click()
        page.get_by_role("option", name=track_label(track), exact=True).click()
        shows_frame(page, track["best_frame"])
        assert "Verdict: CLOSED DOOR" in headline(page)
        assert page.locator(".js-plotly-plot").count() >= 2, "the strip and the door map"
    finally:
        page.close()


def _door_map_of_strip_pass(bag: Path, tracks: TrackParams) -> dict[str, Any]:
    """The door map the strip's pass sends, run in this process."""
    out: queue.Queue[Any] = queue.Queue()
    _strip_pass(
        str(bag), {}, "/camera/depth/points", Params(), tracks, "map", out, threading.Event()
    )
    sent = []
    while not out.empty():
        sent.append(out.get())
    maps = [m[1] for m in sent if isinstance(m, tuple) and m[0] == "map"]
    assert len(maps) == 1 and sent[-1] is None
    return maps[0]


def test_the_strip_pass_builds_the_door_map_with_the_parameter_files_tracks(
    drive_bag: Path,
) -> None:
    default = _door_map_of_strip_pass(drive_bag, TrackParams())
    # a door only 0.5 m away counts as in a frame's view: the frames it was missed in drop out
    near = _door_map_of_strip_pass(drive_bag, TrackParams(max_range_m=0.5))
    (door,) = default["doors"]
    (near_door,) = near["doors"]
    assert door["frames_in_view"] > door["frames_closed"]
    assert near_door["frames_in_view"] == near_door["frames_closed"] == door["frames_closed"]


def test_a_parameter_file_sets_the_door_maps_tracks_and_the_saved_file_keeps_them(
    app: AppHandle,
) -> None:
    import viser

    from rbcdd.params import params_and_tracks, toml_tables

    a = app.app

    class _Upload:
        def __init__(self, name: str, content: bytes) -> None:
            self.target = type("T", (), {"value": viser.UploadedFile(name, content)})()

    a._load_params(_Upload("p.toml", b"[tracks]\nmax_range_m = 3.0\n"))  # type: ignore[arg-type]
    assert a.tracks == TrackParams(max_range_m=3.0) and a.params == Params()
    assert params_and_tracks(toml_tables(a.params_toml())) == (
        Params(),
        TrackParams(max_range_m=3.0),
    )
    a._load_params(_Upload("bad.toml", b"[tracks]\nmax_range_m = -1.0\n"))  # type: ignore[arg-type]
    assert a.notices[-1].title == "Cannot load parameters" and "max_range_m" in a.notices[-1].body
    assert a.tracks == TrackParams(max_range_m=3.0)
    a._reset_params()
    assert a.tracks == TrackParams()
    assert a.wait_idle(60)
