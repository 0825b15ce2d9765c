"""End-to-end tests of the debugger in a real browser (Debian's chromium through Playwright).

One app (port 0, in-process) and one page serve the whole module, in order: the layers and
their toggles, the verdicts of a closed-door and a no-door scan,
a decision threshold moved past the measured value, a slider stepped with the arrow keys (which
must not turn the camera), two pages sharing one session, a click on a plane, loading another
scan, a corrupt upload, a bad parameter file, the scene snapshots (HTML and ``.viser``)
downloaded and opened, a simulated scan, a scan given with its sidecar, and a clean stop.
"""

from __future__ import annotations

import re
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.layers import CLOUD_DEPS, LAYER_TITLES, LAYERS, verdict_text
from app.main import AppHandle, serve
from app.sources import ASSETS_DIR, OutsideFolderError, contained
from rbcdd.io import load_scan
from rbcdd.params import Params, parse_params_toml
from rbcdd.pipeline import Pipeline

pytestmark = [pytest.mark.browser, pytest.mark.slow]

OFFICE = ASSETS_DIR / "real" / "office1.pcd"
NO_DOOR = ASSETS_DIR / "real" / "capture0001.pcd"
VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_MS = 45_000  # software WebGL on a shared CI box is slow; the waits end as soon as it shows


# --------------------------------------------------------------------------------------------
# fixtures and helpers


@pytest.fixture(scope="module")
def app(browser: Any) -> Iterator[AppHandle]:
    handle = serve(None, port=0, block=False)
    yield handle
    handle.stop()


@pytest.fixture(scope="module")
def page(browser: Any, app: AppHandle) -> Iterator[Any]:
    pg = browser.new_page(viewport=VIEWPORT)
    pg.set_default_timeout(TIMEOUT_MS)
    pg.goto(app.url)
    pg.get_by_text("Verdict: CLOSED DOOR").wait_for()
    yield pg
    if not pg.is_closed():
        pg.close()


def wait_text(page: Any, text: str) -> None:
    """Wait until ``text`` is somewhere in the page's visible text."""
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, timeout=TIMEOUT_MS)


def headline(page: Any) -> str:
    """The headline block: the verdict, the scan, and the run it came from."""
    return str(page.locator("h3", has_text="Verdict:").first.locator("xpath=..").inner_text())


def open_tab(page: Any, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def control(page: Any, label: str) -> Any:
    """The input of the GUI control labelled ``label`` (a slider's number box)."""
    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    target = page.locator(f"[id='{lab.get_attribute('for')}']")
    if "Slider" in (target.get_attribute("class") or ""):
        return target.locator("xpath=following-sibling::div//input").first
    return target


def slider_thumb(page: Any, label: str) -> Any:
    """The keyboard-focusable thumb of the slider labelled ``label``."""
    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    return page.locator(f"[id='{lab.get_attribute('for')}']").get_by_role("slider")


def camera_position(app: AppHandle) -> np.ndarray:
    """Where the (only) browser's camera is, as it last told the server."""
    clients = list(app.server.get_clients().values())
    assert len(clients) == 1, "one page is expected to be connected"
    return np.array(clients[0].camera.position, dtype=np.float64)


def recorded_verdict(recording: bytes) -> str | None:
    """The text of the ``/verdict`` label in a ``.viser`` recording (None if it has none).

    The format is viser's: the uncompressed size (8 bytes, little-endian), then one zstd frame
    holding the msgpack length (8 bytes), the msgpack metadata and the binary buffers.
    """
    import msgspec
    import zstandard

    size = int.from_bytes(recording[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(recording[8:], max_output_size=size)
    assert len(inner) == size
    n = int.from_bytes(inner[:8], "little")
    meta = msgspec.msgpack.decode(inner[8 : 8 + n])
    assert isinstance(meta, dict) and meta["messages"], "an empty recording"
    text = None
    for _, message in meta["messages"]:
        if message.get("name") != "/verdict":
            continue
        if message.get("type") == "LabelMessage":
            text = message["props"]["text"]
        elif "text" in message.get("updates", {}):
            text = message["updates"]["text"]
    return text


def set_number(page: Any, label: str, value: float) -> None:
    open_tab(page, "Parameters")
    box = control(page, label)
    box.fill(f"{value:g}")
    box.press("Enter")


def close_notifications(page: Any) -> None:
    buttons = page.locator(".mantine-Notification-closeButton")
    for _ in range(buttons.count()):
        buttons.first.click()
    page.wait_for_timeout(400)


def idle(app: AppHandle) -> None:
    assert app.app.wait_idle(60), "the worker did not finish"


def flipping_value(name: str, candidates: list[float]) -> float:
    """A value of ``rules.<name>`` that turns office1's door into no door (per the library)."""
    pipe = Pipeline(load_scan(OFFICE))
    for v in candidates:
        if not pipe.run(Params().replace(f"rules.{name}", v)).decision.closed_door:
            return v
    raise AssertionError(f"no value of rules.{name} in {candidates} flips office1's verdict")


# --------------------------------------------------------------------------------------------
# tests, in the order they run


def test_layers_exist_and_toggle(page: Any, app: AppHandle) -> None:
    idle(app)
    for name in LAYERS:
        assert app.server.scene.get_handle_by_name(f"/layers/{name}") is not None
    counts = app.app.layers.point_counts()
    assert counts["aligned"] > 10_000, counts
    assert app.server.scene.get_handle_by_name("/layers/boxes/edges") is not None
    open_tab(page, "Scene")
    for name in LAYERS:
        assert page.locator("label", has_text=LAYER_TITLES[name]).first.is_visible()
    frame = app.app.layers.frames["normals"]
    assert not frame.visible
    toggle = control(page, LAYER_TITLES["normals"])
    toggle.check()
    page.wait_for_function("() => true")  # let the websocket round trip happen
    deadline = time.monotonic() + 20
    while not frame.visible and time.monotonic() < deadline:
        time.sleep(0.05)
    assert frame.visible, "the normals toggle did not reach the server"
    assert app.app.layers.point_counts()["normals"] > 10_000, "a shown layer must be drawn"
    toggle.uncheck()
    while frame.visible and time.monotonic() < deadline + 20:
        time.sleep(0.05)
    assert not frame.visible


def test_closed_door_verdict_with_rule_table(page: Any, app: AppHandle) -> None:
    shown = app.app.shown
    assert shown is not None and shown.result.decision.closed_door
    assert "Verdict: CLOSED DOOR" in headline(page)
    open_tab(page, "Verdict")
    door = shown.result.decision.doors[0]
    wait_text(page, f"Plane {door.plane_id} (door, passes every rule)")
    text = page.locator("body").inner_text()
    for check in door.checks:
        assert f"{check.rule} {check.name}" in text
    assert "✓ pass" in text and "threshold" in text and "margin" in text
    for stage in ("align", "normals", "segment", "planes", "extents", "rules"):
        assert page.get_by_role("cell", name=stage, exact=True).count() >= 1
    close_notifications(page)
    page.wait_for_timeout(1500)  # a few frames of the software renderer
    assert page.screenshot().startswith(b"\x89PNG")


def test_decision_threshold_past_the_measured_value_flips_the_verdict(
    page: Any, app: AppHandle
) -> None:
    tol = flipping_value("width_tol_m", [0.01, 0.02, 0.04, 0.06])
    set_number(page, "width_tol_m", tol)
    page.get_by_text("Verdict: no closed door").wait_for()
    idle(app)
    assert app.app.params.rules.width_tol_m == tol
    shown = app.app.shown
    assert shown is not None and not shown.result.decision.closed_door
    assert shown.result.recomputed == ("rules",), "a decision threshold must re-run only the rules"
    wait_text(page, f"rules.width_tol_m = {tol:g}")
    set_number(page, "width_tol_m", 0.2)
    page.get_by_text("Verdict: CLOSED DOOR").wait_for()


def test_arrow_keys_step_a_slider_and_leave_the_camera_alone(page: Any, app: AppHandle) -> None:
    idle(app)
    step = 0.01  # rules.width_tol_m's slider step
    start = app.app.params.rules.width_tol_m
    page.wait_for_timeout(1000)  # let the camera settle (its position reaches the server)
    before = camera_position(app)
    open_tab(page, "Parameters")
    thumb = slider_thumb(page, "width_tol_m")
    thumb.focus()
    page.keyboard.down("ArrowRight")  # held for a while: viser turns the camera while a key is held
    page.wait_for_timeout(400)
    page.keyboard.up("ArrowRight")
    wait_text(page, f"rules.width_tol_m = {round(start + step, 9)}")
    idle(app)
    assert app.app.params.rules.width_tol_m == pytest.approx(start + step)
    page.wait_for_timeout(1000)
    np.testing.assert_allclose(camera_position(app), before, atol=1e-6)
    thumb.press("ArrowLeft")
    wait_text(page, f"rules.width_tol_m = {start}")
    # the same key held on the page itself still turns the camera: only sliders keep it
    page.evaluate("() => document.activeElement && document.activeElement.blur()")
    page.keyboard.down("ArrowRight")
    page.wait_for_timeout(400)
    page.keyboard.up("ArrowRight")
    deadline = time.monotonic() + 20
    while np.allclose(camera_position(app), before, atol=1e-3) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not np.allclose(camera_position(app), before, atol=1e-3), "keyboard camera is broken"
    idle(app)
    assert app.app.params.rules.width_tol_m == start


def test_two_pages_see_the_same_change(browser: Any, page: Any, app: AppHandle) -> None:
    second = browser.new_page(viewport={"width": 800, "height": 600})
    second.set_default_timeout(TIMEOUT_MS)
    try:
        second.goto(app.url)
        second.get_by_text("Verdict: CLOSED DOOR").wait_for()
        width = flipping_value("door_width_m", [1.6, 2.0, 0.5])
        set_number(second, "door_width_m", width)  # moved on the second page ...
        page.get_by_text("Verdict: no closed door").wait_for()  # ... shows on the first
        open_tab(page, "Parameters")
        assert float(control(page, "door_width_m").input_value()) == width
        idle(app)
        assert app.app.params.rules.door_width_m == width
        app.app.set_params(Params(), "reset by the test")
        second.get_by_text("Verdict: CLOSED DOOR").wait_for()
        page.get_by_text("Verdict: CLOSED DOOR").wait_for()
        assert float(control(second, "door_width_m").input_value()) == Params().rules.door_width_m
    finally:
        second.close()


def test_clicking_a_plane_shows_its_details(page: Any, app: AppHandle) -> None:
    idle(app)
    shown = app.app.shown
    assert shown is not None
    door = shown.result.decision.doors[0].plane_id
    vertices = app.app.layers.surface_vertices(door)
    assert len(vertices) > 0
    centroid = shown.result.planes.planes[door].centroid
    target = vertices[np.argmin(np.linalg.norm(vertices - centroid, axis=1))]
    other = next(c for c in app.app.plane_pick.options if not c.startswith(f"P{door} "))
    open_tab(page, "Verdict")
    control(page, "plane").click()
    page.get_by_role("option", name=other, exact=True).click()
    wait_text(page, f"Plane {other.split()[0][1:]}: ")
    # look from the sensor straight at a point of the door's surface, and click the middle
    for client in app.server.get_clients().values():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = (0.0, 0.0, 0.0)
        client.camera.look_at = tuple(float(v) for v in target)
    page.wait_for_timeout(1500)
    box = page.locator("canvas").first.bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    wait_text(page, f"Plane {door}: door")
    text = page.locator("body").inner_text()
    assert "clipped sides:" in text and "offset" in text and "points (region" in text
    assert "detail" in text, "the clicked door's rule table is missing"


def test_loading_another_scan_updates_everything(page: Any, app: AppHandle) -> None:
    open_tab(page, "Scene")
    before = app.app.shown
    assert before is not None
    control(page, "scan").click()
    page.get_by_role("option", name=NO_DOOR.name, exact=True).click()
    page.get_by_text("Verdict: no closed door").wait_for()
    idle(app)
    shown = app.app.shown
    assert shown is not None and shown.request.source.path == NO_DOOR
    assert not shown.result.decision.closed_door
    assert set(shown.result.recomputed) == {
        "align",
        "normals",
        "segment",
        "planes",
        "extents",
        "rules",
    }
    assert set(shown.plan.clouds) | set(shown.plan.pending) == set(CLOUD_DEPS)
    assert NO_DOOR.name in headline(page)
    wait_text(page, f"{NO_DOOR.name}: 640×480 points")
    open_tab(page, "Verdict")
    wait_text(page, shown.result.decision.reason)
    close_notifications(page)
    page.wait_for_timeout(1500)
    assert page.screenshot().startswith(b"\x89PNG")
    # next / previous walk the scan list
    labels = list(app.app._sources)
    after = labels[(labels.index(NO_DOOR.name) + 1) % len(labels)]
    open_tab(page, "Scene")
    page.get_by_role("button", name="next scan ▶").click()
    page.locator("h3", has_text="Verdict:").locator("xpath=..").get_by_text(
        after, exact=True
    ).wait_for()
    page.get_by_role("button", name="◀ previous scan").click()
    page.locator("h3", has_text="Verdict:").locator("xpath=..").get_by_text(
        NO_DOOR.name, exact=True
    ).wait_for()


def test_corrupt_upload_shows_an_error_and_keeps_the_scan(page: Any, app: AppHandle) -> None:
    idle(app)
    before = app.app.shown
    assert before is not None
    open_tab(page, "Scene")
    page.locator("input[type=file][accept*='.pcd']").set_input_files(
        files=[
            {
                "name": "broken.pcd",
                "mimeType": "application/octet-stream",
                "buffer": b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nthis is not a header\n",
            }
        ]
    )
    page.locator(".mantine-Notification-root", has_text="Cannot load scan").wait_for()
    assert (
        "broken.pcd"
        in page.locator(".mantine-Notification-root", has_text="Cannot load scan").inner_text()
    )
    idle(app)
    assert app.app.shown is before, "the previous scan must stay on screen"
    assert before.request.source.label in headline(page)
    # the server still serves: a fresh page gets the same scan, and changes still run
    fresh = page.context.browser.new_page(viewport={"width": 900, "height": 700})
    try:
        fresh.goto(app.url)
        fresh.get_by_text(before.request.source.label).first.wait_for()
    finally:
        fresh.close()
    set_number(page, "min_door_points", 160)
    wait_text(page, "rules.min_door_points = 160")


def test_bad_parameter_file_shows_the_param_error(page: Any, app: AppHandle) -> None:
    open_tab(page, "Parameters")
    page.locator("input[type=file][accept*='.toml']").set_input_files(
        files=[
            {
                "name": "bad.toml",
                "mimeType": "text/plain",
                "buffer": b"[rules]\ndoor_width_m = 42.0\n",
            }
        ]
    )
    note = page.locator(".mantine-Notification-root", has_text="Cannot load parameters")
    note.wait_for()
    assert "rules.door_width_m" in note.inner_text()
    with page.expect_download() as download:
        page.get_by_role("button", name="Save params (TOML)").click()
    saved = Path(download.value.path()).read_text(encoding="utf-8")
    assert parse_params_toml(saved, "download") == app.app.params


def test_snapshot_buttons_download_the_scene(
    browser: Any, page: Any, app: AppHandle, tmp_path: Path
) -> None:
    idle(app)
    shown = app.app.shown
    assert shown is not None
    label = shown.request.source.label
    expected = verdict_text(shown.result, label)
    stem = f"{Path(label).stem}_{'closed_door' if shown.result.decision.closed_door else 'no_door'}"
    open_tab(page, "Scene")
    with page.expect_download() as download:
        page.get_by_role("button", name="Save scene (.viser)").click()
    assert download.value.suggested_filename == f"{stem}.viser"
    recording = Path(download.value.path()).read_bytes()
    assert recorded_verdict(recording) == expected
    with page.expect_download() as download:
        page.get_by_role("button", name="Save scene (HTML)").click()
    assert download.value.suggested_filename == f"{stem}.html"
    html = tmp_path / download.value.suggested_filename
    download.value.save_as(html)
    assert "__VISER_EMBED_DATA__" in html.read_text(encoding="utf-8")
    # the page stands alone: opened from disk, with no server, it shows the scene and verdict
    viewer = browser.new_page(viewport={"width": 800, "height": 600})
    try:
        viewer.goto(html.as_uri())
        viewer.wait_for_function(
            "() => window.__viserSceneTree && '/verdict' in window.__viserSceneTree.getState()",
            timeout=TIMEOUT_MS,
        )
        nodes = viewer.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
        assert "/layers/boxes/edges" in nodes and "/layers/aligned/points" in nodes
        text = viewer.evaluate(
            "() => window.__viserSceneTree.getState()['/verdict'].message.props.text"
        )
        assert text == expected
    finally:
        viewer.close()


def test_simulate_button_shows_a_simulated_scan(page: Any, app: AppHandle) -> None:
    from app.scenario import Scenario

    idle(app)
    open_tab(page, "Scenario")
    control(page, "state").click()
    page.get_by_role("option", name="wall", exact=True).click()
    expected = Scenario(state="wall").label
    page.get_by_role("button", name="Simulate scan").click()
    page.locator("h3", has_text="Verdict:").locator("xpath=..").get_by_text(
        expected, exact=True
    ).wait_for()
    idle(app)
    shown = app.app.shown
    assert shown is not None and shown.request.source.label == expected
    assert shown.result.scan.sidecar["label"] == "wall"
    word = "CLOSED DOOR" if shown.result.decision.closed_door else "no closed door"
    assert f"Verdict: {word}" in headline(page)
    assert expected in app.app.scan_pick.options, "a shown simulation joins the scan list"


def test_a_scan_given_with_its_sidecar_is_shown_with_it(browser: Any, tmp_path: Path) -> None:
    """``rbcdd app folder/scan.pcd`` with ``scan.json`` beside it: the sidecar is read (the
    optical frame it names gives the closed door), the folder is served and nothing above."""
    folder = tmp_path / "robot" / "scans"
    folder.mkdir(parents=True)
    shutil.copyfile(OFFICE, folder / "hall.pcd")
    shutil.copyfile(OFFICE.with_suffix(".json"), folder / "hall.json")
    shutil.copyfile(NO_DOOR, tmp_path / "robot" / "above.pcd")
    handle = serve(str(folder / "hall.pcd"), port=0, block=False)
    visitor = browser.new_page(viewport=VIEWPORT)
    visitor.set_default_timeout(TIMEOUT_MS)
    try:
        visitor.goto(handle.url)
        visitor.get_by_text("Verdict: CLOSED DOOR").wait_for()
        assert "hall.pcd" in headline(visitor)
        shown = handle.app.shown
        assert shown is not None and shown.result.scan.source_frame == "optical"
        assert folder.resolve() in handle.app.roots
        with pytest.raises(OutsideFolderError):
            contained(tmp_path / "robot" / "above.pcd", handle.app.roots)
    finally:
        visitor.close()
        handle.stop()


def _threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.is_alive()}


def test_server_stops_cleanly(browser: Any, page: Any, app: AppHandle) -> None:
    page.close()
    app.stop()
    assert not app.app.worker.alive
    # a fresh server, visited by a browser, must leave no thread behind once stopped
    before = _threads()
    handle = serve(str(NO_DOOR), port=0, block=False)
    visitor = browser.new_page(viewport={"width": 640, "height": 480})
    try:
        visitor.goto(handle.url)
        visitor.get_by_text("Verdict: no closed door").wait_for(timeout=TIMEOUT_MS)
        assert handle.app.wait_idle(60)
    finally:
        visitor.close()
        handle.stop()
    deadline = time.monotonic() + 15
    left = _threads() - before
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = _threads() - before
    assert not left, f"threads left after stop: {sorted(t.name for t in left)}"
