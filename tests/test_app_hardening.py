"""Hardening of the debugger app: bad input, who may read what, and faults.

In-process tests drive the same functions the GUI callbacks call (``_scan_uploaded``,
``_scan_chosen``, ``_open_wrong`` ...) on an app serving a folder made in ``tmp_path``, next to
a folder it must never read; browser tests (marked) repeat the essentials through chromium:

- uploads: every file of the bad-input corpus (tests/bad_inputs.py, without its slow case)
  gives a notification naming the problem and the previous scan stays on screen
  (``python -m benchmarks.reliability`` prints the table); uploads over the size limit are refused
  as soon as the browser announces them, with a message naming the limit;
- access: loopback by default, a warning otherwise; ``..``, absolute paths and symlinks out of
  the served folder are refused wherever a client can name a file;
- faults: a stage that raises on one scan names the stage and keeps the last good result; a
  page closed in the middle of a slow run leaves no thread behind.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import viser
from viser import _messages

import app.main as app_main
import rbcdd.pipeline
from app.main import AppHandle, exposure_warning, main, serve
from app.server import DEFAULT_MAX_UPLOAD_MB
from app.sources import ASSETS_DIR, OutsideFolderError, contained, file_source, scan_files
from benchmarks.bad_inputs import make_corpus
from rbcdd.errors import ParamError

OFFICE = ASSETS_DIR / "real" / "office1.pcd"
NO_DOOR = ASSETS_DIR / "real" / "capture0001.pcd"
MAX_UPLOAD_MB = 1.0


# --------------------------------------------------------------------------------------------
# fixtures and helpers


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``served/`` (two scans, links out) beside ``outside/`` (a secret scan)."""
    root = tmp_path_factory.mktemp("hardening")
    served, outside = root / "served", root / "outside"
    served.mkdir()
    outside.mkdir()
    for src, name in ((OFFICE, "a_office"), (NO_DOOR, "b_nodoor"), (NO_DOOR, "c_swapped")):
        shutil.copyfile(src, served / f"{name}.pcd")
        shutil.copyfile(src.with_suffix(".json"), served / f"{name}.json")
    shutil.copyfile(OFFICE, outside / "secret.pcd")
    (served / "link.pcd").symlink_to(outside / "secret.pcd")
    (served / "linked_dir").symlink_to(outside, target_is_directory=True)
    return root


@pytest.fixture(scope="module")
def hard_app(tree: Path) -> Iterator[tuple[AppHandle, str]]:
    """The app serving ``served/`` with a small upload limit, as if bound beyond loopback."""
    err = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stderr(err):
        mp.setattr(app_main, "_is_loopback", lambda host: False)
        handle = serve(str(tree / "served"), port=0, block=False, max_upload_mb=MAX_UPLOAD_MB)
    assert handle.app.wait_idle(60)
    yield handle, err.getvalue()
    handle.stop()


def drain(handle: AppHandle) -> None:
    assert handle.app.wait_idle(60), "the worker did not finish"


def upload_event(name: str, content: bytes) -> Any:
    """What viser hands an ``on_upload`` callback (no client: the app's code path is the same)."""
    return SimpleNamespace(target=SimpleNamespace(value=viser.UploadedFile(name, content)))


def show(handle: AppHandle, label: str) -> None:
    handle.app.load_source(handle.app._sources[label])
    drain(handle)
    shown = handle.app.shown
    assert shown is not None and shown.request.source.label == label


def start_message(size: int, name: str = "big.pcd") -> Any:
    return _messages.FileTransferStartUpload(
        source_component_uuid="",
        transfer_uuid=f"t-{size}",
        filename=name,
        mime_type="application/octet-stream",
        part_count=max(1, size // (512 * 1024)),
        size_bytes=size,
    )


# --------------------------------------------------------------------------------------------
# uploads


def test_bad_input_corpus_through_the_upload_path(
    hard_app: tuple[AppHandle, str], tmp_path: Path
) -> None:
    handle, _ = hard_app
    app = handle.app
    corpus = tmp_path / "corpus"
    cases = make_corpus(corpus)
    assert not any(c.slow for c in cases)
    show(handle, "a_office.pcd")
    for case in cases:
        before = app.shown
        assert before is not None
        n_notices = len(app.notices)
        app._scan_uploaded(upload_event(case.name, case.path(corpus).read_bytes()))
        drain(handle)
        new = app.notices[n_notices:]
        # uploads carry no sidecar: a case that is bad only through its sidecar uploads fine
        expect = "verdict" if case.extra else case.expect
        if expect == "error":
            assert len(new) == 1, (case.name, new)
            note = new[0]
            assert note.title in ("Cannot load scan", "Cannot load upload"), case.name
            assert case.name in note.body and case.message in note.body, (case.name, note.body)
            assert app.shown is before, f"{case.name}: the previous scan must stay"
        else:
            shown = app.shown
            assert shown is not None and shown is not before, case.name
            assert shown.request.source.label.endswith(case.name)
            assert not [n for n in new if n.color == "red"], (case.name, new)
            if case.closed_door is not None:
                assert shown.result.decision.closed_door is case.closed_door, case.name
            if case.note:
                assert any(case.note in n for n in shown.result.scan.notes), case.name
            show(handle, "a_office.pcd")
    # still usable: a change runs on the scan on screen
    app._param_changed("rules.min_door_points", 150)
    drain(handle)
    assert app.shown is not None and app.shown.request.source.label == "a_office.pcd"
    assert app.shown.request.params.rules.min_door_points == 150
    app._reset_params()
    drain(handle)


def test_upload_limit_refuses_before_reading(hard_app: tuple[AppHandle, str]) -> None:
    handle, _ = hard_app
    app, gui = handle.app, handle.server.gui
    limit = int(MAX_UPLOAD_MB * 1024 * 1024)
    assert app.upload_limit.max_bytes == limit
    handlers = handle.server._websock_server._incoming_handlers[_messages.FileTransferStartUpload]
    assert gui._handle_file_transfer_start not in handlers, "the limit is not in front of viser's"
    (start,) = handlers
    uuid = app.upload._impl.uuid
    big = start_message(limit + 1)
    big.source_component_uuid = uuid
    start(0, big)
    assert big.transfer_uuid not in gui._current_file_upload_states, "its parts would be kept"
    assert app.notices[-1].title == "Upload refused"
    assert "big.pcd" in app.notices[-1].body and "limited to 1 MB" in app.notices[-1].body
    small = start_message(limit)
    small.source_component_uuid = uuid
    start(0, small)
    assert small.transfer_uuid in gui._current_file_upload_states, "within the limit: accepted"
    gui._current_file_upload_states.pop(small.transfer_uuid)
    # the callbacks check again (in case the early check could not be installed)
    before = app.shown
    app._scan_uploaded(upload_event("huge.pcd", b"\0" * (limit + 1)))
    app._load_params(upload_event("huge.toml", b"#" * (limit + 1)))
    app.failures._uploaded(upload_event("huge.json", b" " * (limit + 1)))
    drain(handle)
    assert [n.title for n in app.notices[-3:]] == ["Upload refused"] * 3
    assert app.shown is before


def test_upload_limit_is_configurable(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, Any] = {}
    monkeypatch.setattr(app_main, "serve", lambda *a, **kw: seen.update(kw))
    assert main(["--max-upload-mb", "2.5"]) == 0
    assert seen["max_upload_mb"] == 2.5 and seen["host"] == "127.0.0.1"
    assert main([]) == 0
    assert seen["max_upload_mb"] == DEFAULT_MAX_UPLOAD_MB == 64.0
    monkeypatch.undo()
    with pytest.raises(ParamError, match="max_upload_mb must be > 0"):
        serve(None, port=0, block=False, max_upload_mb=0)


# --------------------------------------------------------------------------------------------
# who may read what


def test_loopback_by_default_and_a_warning_otherwise(
    hard_app: tuple[AppHandle, str], tree: Path
) -> None:
    import inspect

    assert inspect.signature(serve).parameters["host"].default == "127.0.0.1"
    for host in ("127.0.0.1", "::1", "localhost"):
        assert exposure_warning(host, 8080, None) is None
    text = exposure_warning("0.0.0.0", 8080, tree / "served")
    assert text is not None
    assert "anyone who can reach port 8080 can read the scans in" in text
    assert str(tree / "served") in text
    handle, stderr = hard_app
    assert handle.server.get_host() == "127.0.0.1"
    assert f"anyone who can reach port {handle.port} can read the scans in" in stderr


def test_containment_check(tree: Path) -> None:
    served = tree / "served"
    assert contained(served / "a_office.pcd", [served]) == (served / "a_office.pcd").resolve()
    for path in (
        served / ".." / "outside" / "secret.pcd",
        tree / "outside" / "secret.pcd",
        served / "link.pcd",
        served / "linked_dir" / "secret.pcd",
        Path("/etc/passwd"),
    ):
        with pytest.raises(OutsideFolderError, match="outside the served folder"):
            contained(path, [served])
    assert [p.name for p in scan_files(served)] == ["a_office.pcd", "b_nodoor.pcd", "c_swapped.pcd"]


def test_scan_list_never_leaves_the_folder(hard_app: tuple[AppHandle, str], tree: Path) -> None:
    handle, _ = hard_app
    app = handle.app
    listed = {label for label in app._sources if not label.startswith("upload")}
    assert listed == {"a_office.pcd", "b_nodoor.pcd", "c_swapped.pcd"}
    show(handle, "a_office.pcd")
    before = app.shown
    # a client may send any dropdown value: only listed labels are looked up, never paths
    for value in ("../outside/secret.pcd", str(tree / "outside" / "secret.pcd"), "link.pcd"):
        app.scan_pick.value = value
        app._scan_chosen(SimpleNamespace(client=object()))
        drain(handle)
        assert app.shown is before
    app.scan_pick.value = "a_office.pcd"
    # a listed file swapped for a symlink out of the folder is refused when it is loaded
    swapped = tree / "served" / "c_swapped.pcd"
    swapped.unlink()
    swapped.symlink_to(tree / "outside" / "secret.pcd")
    app.load_source(app._sources["c_swapped.pcd"])
    drain(handle)
    assert app.shown is before
    note = app.notices[-1]
    assert note.title == "Cannot load scan" and "outside the served folder" in note.body
    assert "secret" not in note.body, "the refusal must not say where the link points"
    # a sidecar that links out is refused too
    side = tree / "served" / "b_nodoor.json"
    saved = side.read_bytes()
    side.unlink()
    side.symlink_to(tree / "outside" / "secret.pcd")
    try:
        source = file_source(tree / "served" / "b_nodoor.pcd", roots=app.roots)
        with pytest.raises(OutsideFolderError):
            source.load()
    finally:
        side.unlink()
        side.write_bytes(saved)


def test_failures_view_refuses_files_outside(hard_app: tuple[AppHandle, str], tree: Path) -> None:
    from rbcdd.eval import EvalRecord, EvalReport, Truth

    handle, _ = hard_app
    app = handle.app
    show(handle, "a_office.pcd")
    before = app.shown
    outside = ["../outside/secret.pcd", str(tree / "outside" / "secret.pcd"), "link.pcd"]
    outside += ["linked_dir/secret.pcd", "missing.pcd"]
    records = [
        EvalRecord(i, Path(f).stem, f, Truth("closed", True), predicted_closed=False)
        for i, f in enumerate([*outside, "b_nodoor.pcd"])
    ]
    report = EvalReport(records=tuple(records), source={"kind": "files"})
    app.failures.load_report(json.dumps(report.to_json()).encode(), "eval.json", None)
    assert app.failures.report is not None and len(app.failures.report.wrong) == 6
    bodies = set()
    for w in app.failures.report.wrong[:5]:
        app.failures.open_wrong(w)
        drain(handle)
        assert app.shown is before, w.file
        note = app.notices[-1]
        assert note.title == "Cannot open scan", (w.file, note)
        assert str(tree) not in note.body, "no server path in what a client sees"
        bodies.add(note.body.replace(Path(str(w.file)).name, "NAME"))
    assert len(bodies) == 1, "the same words whether the file is missing or outside"
    app.failures.open_wrong(app.failures.report.wrong[5])  # inside the folder: loads
    drain(handle)
    assert app.shown is not None and app.shown.request.source.label.startswith("b_nodoor")


def test_upload_names_cannot_escape_the_uploads_folder(
    hard_app: tuple[AppHandle, str], tree: Path
) -> None:
    handle, _ = hard_app
    app = handle.app
    show(handle, "a_office.pcd")
    content = OFFICE.read_bytes()[:1000]  # a cut PCD: refused after it is written
    for name in ("../../escaped.pcd", str(tree / "escaped.pcd"), "..\\..\\escaped.pcd"):
        app._scan_uploaded(upload_event(name, content))
        drain(handle)
    assert not list(tree.rglob("escaped*")), "an upload was written outside the uploads folder"
    written = list(Path(app._tmp.name).iterdir())
    assert written and all(p.parent == Path(app._tmp.name) for p in written)
    # a parameter file is read from the upload's bytes; its name opens nothing
    app._load_params(upload_event("/etc/passwd", b"[rules]\nmin_door_points = 140\n"))
    drain(handle)
    assert app.params.rules.min_door_points == 140
    app._reset_params()
    drain(handle)


# --------------------------------------------------------------------------------------------
# faults


def fail_segment_on(monkeypatch: pytest.MonkeyPatch, points: np.ndarray) -> None:
    """Make the segment stage raise for the scan whose normals stage gave ``points`` only."""
    original = rbcdd.pipeline.segment_planes

    def segment(normals: Any, params: Any) -> Any:
        if np.array_equal(normals.points, points, equal_nan=True):
            raise FloatingPointError("injected for one scan")
        return original(normals, params)

    monkeypatch.setattr(rbcdd.pipeline, "segment_planes", segment)


def test_a_stage_that_raises_on_one_scan(
    hard_app: tuple[AppHandle, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    handle, _ = hard_app
    app = handle.app
    show(handle, "b_nodoor.pcd")
    nodoor_points = app.shown.result.normals.points  # type: ignore[union-attr]
    show(handle, "a_office.pcd")
    good = app.shown
    fail_segment_on(monkeypatch, nodoor_points)
    app._pipelines.clear()  # no cached stages: the patched one runs
    app.load_source(app._sources["b_nodoor.pcd"])
    drain(handle)
    assert app.shown is good, "the last good result must stay on screen"
    note = app.notices[-1]
    assert note.title == "Stage 'segment' failed"
    assert "b_nodoor.pcd" in note.body and "injected for one scan" in note.body
    assert "segment" in app.status.content and "last good result" in app.status.content
    assert app.scan_pick.value == "a_office.pcd", "the list must point back at what is shown"
    app._param_changed("rules.min_door_points", 145)  # the next change runs normally
    drain(handle)
    shown = app.shown
    assert shown is not None and shown is not good
    assert shown.request.source.label == "a_office.pcd"
    assert shown.request.params.rules.min_door_points == 145
    assert app.worker.alive
    app._reset_params()
    drain(handle)


def test_an_apply_that_raises_does_not_kill_the_worker(
    hard_app: tuple[AppHandle, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    handle, _ = hard_app
    app = handle.app
    show(handle, "a_office.pcd")
    good = app.shown

    def broken(*args: Any) -> None:
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(app.layers, "commit", broken)
    app._param_changed("rules.min_door_points", 146)
    drain(handle)
    assert app.notices[-1].title == "Unexpected error" and "drawing failed" in app.notices[-1].body
    monkeypatch.undo()
    assert app.worker.alive
    app._param_changed("rules.min_door_points", 147)
    drain(handle)
    assert app.shown is not good and app.shown is not None
    assert app.shown.request.params.rules.min_door_points == 147
    app._reset_params()
    drain(handle)


# --------------------------------------------------------------------------------------------
# in a real browser


@pytest.fixture
def page(browser: Any, hard_app: tuple[AppHandle, str]) -> Iterator[Any]:
    from test_app_browser import TIMEOUT_MS

    handle, _ = hard_app
    show(handle, "a_office.pcd")
    pg = browser.new_page(viewport={"width": 1100, "height": 750})
    pg.set_default_timeout(TIMEOUT_MS)
    pg.goto(handle.url)
    pg.get_by_text("Verdict: CLOSED DOOR").wait_for()
    yield pg
    if not pg.is_closed():
        pg.close()


def notification(page: Any, title: str) -> str:
    note = page.locator(".mantine-Notification-root", has_text=title).last
    note.wait_for()
    return str(note.inner_text())


@pytest.mark.browser
@pytest.mark.slow
def test_browser_bad_uploads_and_the_size_limit(
    page: Any, hard_app: tuple[AppHandle, str], tmp_path: Path
) -> None:
    from test_app_browser import headline, open_tab

    handle, _ = hard_app
    before = handle.app.shown
    assert before is not None
    cases = {c.name: c for c in make_corpus(tmp_path)}
    file_input = page.locator("input[type=file][accept*='.pcd']")
    open_tab(page, "Scene")
    for name in ("truncated.pcd", "mesh.ply"):
        file_input.set_input_files(str(cases[name].path(tmp_path)))
        text = notification(page, cases[name].message)
        assert name in text
        drain(handle)
        assert handle.app.shown is before
        assert "a_office.pcd" in headline(page)
    big = b"\0" * (int(MAX_UPLOAD_MB * 1024 * 1024) + 1)
    file_input.set_input_files(
        files=[{"name": "big.pcd", "mimeType": "application/octet-stream", "buffer": big}]
    )
    text = notification(page, "Upload refused")
    assert "big.pcd" in text and "limited to 1 MB" in text
    assert handle.app.upload_limit.refused >= 1, "the early check did not run"
    deadline = time.monotonic() + 10
    while handle.server.gui._current_file_upload_states and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not handle.server.gui._current_file_upload_states
    button = page.get_by_role("button", name="Upload scan or log")
    button.wait_for()
    page.wait_for_function(
        "() => ![...document.querySelectorAll('button')].some("
        "b => b.innerText.includes('Upload scan') && b.disabled)"
    )
    assert handle.app.shown is before


@pytest.mark.browser
@pytest.mark.slow
def test_browser_stage_failure_then_a_normal_change(
    page: Any, hard_app: tuple[AppHandle, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_app_browser import control, headline, open_tab, set_number, wait_text

    handle, _ = hard_app
    app = handle.app
    show(handle, "b_nodoor.pcd")
    nodoor_points = app.shown.result.normals.points  # type: ignore[union-attr]
    show(handle, "a_office.pcd")
    page.get_by_text("Verdict: CLOSED DOOR").wait_for()
    good = app.shown
    assert good is not None
    fail_segment_on(monkeypatch, nodoor_points)
    app._pipelines.clear()
    open_tab(page, "Scene")
    control(page, "scan").click()
    page.get_by_role("option", name="b_nodoor.pcd", exact=True).click()
    text = notification(page, "Stage 'segment' failed")
    assert "b_nodoor.pcd" in text and "injected for one scan" in text
    drain(handle)
    assert app.shown is good
    assert "a_office.pcd" in headline(page) and "Verdict: CLOSED DOOR" in headline(page)
    set_number(page, "min_door_points", 155)
    wait_text(page, "rules.min_door_points = 155")
    drain(handle)
    assert app.shown is not None and app.shown.request.source.label == "a_office.pcd"
    app._reset_params()
    drain(handle)


def _threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.is_alive()}


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.browser
@pytest.mark.slow
def test_browser_closed_during_a_slow_run_leaves_nothing_behind(
    browser: Any, page: Any, hard_app: tuple[AppHandle, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_app_browser import set_number

    handle, _ = hard_app
    app = handle.app
    # warm-up: a change through the page, so viser's thread pool has its threads already
    set_number(page, "min_door_points", 151)
    page.get_by_text("rules.min_door_points = 151").first.wait_for()
    drain(handle)
    baseline, fds = _threads(), _open_fds()
    started = threading.Event()
    original = rbcdd.pipeline.decide

    def slow_decide(*args: Any, **kwargs: Any) -> Any:
        started.set()
        time.sleep(3.0)
        return original(*args, **kwargs)

    monkeypatch.setattr(rbcdd.pipeline, "decide", slow_decide)
    set_number(page, "min_door_points", 152)
    assert started.wait(20), "the slow run did not start"
    page.close()  # the client goes away while the rules stage runs
    drain(handle)
    monkeypatch.undo()
    assert app.shown is not None and app.shown.request.params.rules.min_door_points == 152
    deadline = time.monotonic() + 15
    while (handle.server.get_clients() or _threads() - baseline) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not handle.server.get_clients(), "the closed page is still a client"
    left = _threads() - baseline
    assert not left, f"threads left: {sorted(t.name for t in left)}"
    assert _open_fds() <= fds + 2, "file handles left open"
    assert app.worker.alive
    fresh = browser.new_page(viewport={"width": 800, "height": 600})
    try:
        fresh.goto(handle.url)
        fresh.get_by_text("rules.min_door_points = 152").first.wait_for()
    finally:
        fresh.close()
    app._reset_params()
    drain(handle)
