"""The debugger against a hostile user: markup injected through names and reports, uploads
that lie about their size, parameter files and reports built to break the parser, and paths
probed through the Failures tab.

In-process tests drive the functions the GUI callbacks call, and a raw websocket client
(``tests/raw_client.py``) sends what a script would; the browser tests (marked) show every
hostile name in Debian's chromium and check that no script ran and the text is shown as typed.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import viser
from raw_client import PART, RawClient, start_upload, until, upload_part

from app.main import AppHandle, serve
from app.sources import ASSETS_DIR
from rbcdd.eval import DecidingRule, EvalRecord, EvalReport, Truth

OFFICE = ASSETS_DIR / "real" / "office1.pcd"
NO_DOOR = ASSETS_DIR / "real" / "capture0001.pcd"
MAX_UPLOAD_MB = 1.0
# each payload, if rendered as HTML, runs a script that sets window.__xss
SCAN_NAME = "<iframe srcdoc='<img src=x onerror=parent.__xss=1>'>.pcd"
UPLOAD_NAME = "<img src=x onerror=window.__xss=2>.pcd"
REPORT_NAME = "<img src=x onerror=window.__xss=3>.json"
LABEL = "<script>window.__xss=4</script>"
DETAIL = "<img src=x onerror=window.__xss=5>"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A served folder holding a scan with a hostile name (and its sidecar), beside a folder
    holding a report and a scan it does not name."""
    root = tmp_path_factory.mktemp("security")
    folder = root / "served"
    folder.mkdir()
    shutil.copyfile(OFFICE, folder / SCAN_NAME)
    shutil.copyfile(OFFICE.with_suffix(".json"), folder / Path(SCAN_NAME).with_suffix(".json"))
    shutil.copyfile(NO_DOOR, folder / "b_nodoor.pcd")
    shutil.copyfile(NO_DOOR.with_suffix(".json"), folder / "b_nodoor.json")
    reports = root / "reports"
    reports.mkdir()
    for name in ("named", "unnamed"):
        shutil.copyfile(NO_DOOR, reports / f"{name}.pcd")
        shutil.copyfile(NO_DOOR.with_suffix(".json"), reports / f"{name}.json")
    (reports / "eval.json").write_text(json.dumps(_report(_wrong("named", file="named.pcd"))))
    return root


@pytest.fixture(scope="module")
def app(served: Path) -> Iterator[AppHandle]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        handle = serve(
            str(served / "served"),
            port=0,
            block=False,
            eval_report=str(served / "reports" / "eval.json"),
            max_upload_mb=MAX_UPLOAD_MB,
        )
    assert handle.app.wait_idle(60)
    yield handle
    handle.stop()


def drain(handle: AppHandle) -> None:
    assert handle.app.wait_idle(60), "the worker did not finish"


def _wrong(name: str, file: str | None = None, label: str = "closed") -> EvalRecord:
    return EvalRecord(
        0,
        name,
        file,
        Truth(label, True),  # a missed closed door, whatever its label says
        predicted_closed=False,
        decided_by=DecidingRule("missed", 1, 2, "between_walls", DETAIL),
        reason="no closed door",
    )


def _report(*records: EvalRecord) -> dict[str, Any]:
    return EvalReport(records=records, source={"kind": "files"}).to_json()


def upload_event(name: str, content: bytes) -> Any:
    return SimpleNamespace(target=SimpleNamespace(value=viser.UploadedFile(name, content)))


# --------------------------------------------------------------------------------------------
# uploads that lie


def test_an_upload_that_sends_more_than_it_declared_is_stopped_and_freed(app: AppHandle) -> None:
    states = app.server.gui._current_file_upload_states
    uuid = app.app.upload._impl.uuid
    client = RawClient(app.server)
    try:
        n_notices = len(app.app.notices)
        client.send(start_upload(uuid, "liar", 10, 2000, "small.pcd"))
        assert until(lambda: "liar" in states), "the declared 10 bytes are within the limit"
        for i in range(16):  # 8 MB, eight times the limit and far more than declared
            client.send(upload_part(uuid, "liar", i, b"\0" * PART))
            assert sum(len(b) for b in states.get("liar", {}).get("parts", {}).values()) <= 10
        assert until(lambda: "liar" not in states)
        assert until(lambda: len(app.app.notices) > n_notices)
        note = app.app.notices[-1]
        assert note.title == "Upload refused"
        assert "small.pcd: sent more than the 10 bytes it declared" in note.body
        # declared within the limit but sending past it
        client.send(start_upload(uuid, "long", PART * 3, 3, "long.pcd"))
        for i in range(3):
            client.send(upload_part(uuid, "long", i, b"\0" * PART))
        assert until(lambda: "long" not in states)
        assert until(lambda: "limited to 1 MB" in app.app.notices[-1].body)
    finally:
        client.close()


# --------------------------------------------------------------------------------------------
# parameter files and reports built to break the parser


def test_a_deeply_nested_parameter_file_is_a_notification(
    app: AppHandle, capsys: pytest.CaptureFixture[str]
) -> None:
    deep = ("[rules]\nwidth_tol_m = " + "[" * 100_000 + "]" * 100_000).encode()
    app.app._load_params(upload_event("deep.toml", deep))
    note = app.app.notices[-1]
    assert note.title == "Cannot load parameters" and "nested too deeply" in note.body
    assert "Traceback" not in capsys.readouterr().err


def test_a_report_with_a_record_of_the_wrong_shape_is_a_notification(app: AppHandle) -> None:
    data = _report(_wrong("closed_00001"))
    data["records"][0]["name"] = {"state": "closed", "index": 3}
    app.app.failures.load_report(json.dumps(data).encode(), "odd.json", None)
    note = app.app.notices[-1]
    assert note.title == "Cannot read evaluation report"
    assert "record 0 is malformed" in note.body and "name must be a string" in note.body


# --------------------------------------------------------------------------------------------
# paths


def test_a_reports_folder_serves_only_the_scans_it_names(app: AppHandle, served: Path) -> None:
    tab = app.app.failures
    assert tab.report is not None and [w.name for w in tab.report.wrong] == ["named"]
    tab.open_wrong(tab.report.wrong[0])
    drain(app)
    shown = app.app.shown
    assert shown is not None and shown.request.source.path == served / "reports" / "named.pcd"
    # an uploaded report naming the other scan of that folder (which exists) is refused
    bodies = []
    for file in ("unnamed.pcd", str(served / "reports" / "unnamed.pcd"), "missing.pcd"):
        content = json.dumps(_report(_wrong("x", file=file))).encode()
        tab.load_report(content, "upload.json", None)
        tab.open_wrong(tab.report.wrong[0])
        drain(app)
        note = app.app.notices[-1]
        assert note.title == "Cannot open scan" and str(served) not in note.body
        bodies.append(note.body.replace(Path(file).name, "NAME"))
    assert len(set(bodies)) == 1, "the same words whether the file exists or not"
    assert app.app.shown is shown
    assert all(not (served / "reports").resolve().is_relative_to(r) for r in app.app.roots)


# --------------------------------------------------------------------------------------------
# markup, in a real browser


def _no_script_ran(page: Any) -> None:
    page.wait_for_timeout(300)  # an injected image fails to load, then its handler would run
    assert page.evaluate("() => window.__xss") is None, "an injected script ran"


def _shows(page: Any, text: str) -> None:
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, timeout=45_000)


@pytest.mark.browser
@pytest.mark.slow
def test_hostile_names_and_report_fields_are_shown_as_text(
    browser: Any, app: AppHandle, tmp_path: Path
) -> None:
    from test_app_browser import open_tab

    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.set_default_timeout(45_000)
    try:
        page.goto(app.url)
        page.locator("h3", has_text="Verdict:").first.wait_for()
        # a scan in the served folder: its name in the headline and the scan list
        app.app.load_source(app.app._sources[SCAN_NAME])
        drain(app)
        _shows(page, SCAN_NAME)
        _no_script_ran(page)
        # an upload's name, shared with every browser
        open_tab(page, "Scene")
        page.locator("input[type=file][accept*='.pcd']").set_input_files(
            files=[
                {
                    "name": UPLOAD_NAME,
                    "mimeType": "application/octet-stream",
                    "buffer": NO_DOOR.read_bytes(),
                }
            ]
        )
        _shows(page, f"upload: {UPLOAD_NAME}")
        drain(app)
        _no_script_ran(page)
        # a report's file name and its label and detail fields
        report = json.dumps(_report(_wrong("b_nodoor", file="b_nodoor.pcd", label=LABEL)))
        open_tab(page, "Failures")
        page.locator("input[type=file][accept*='.json']").set_input_files(
            files=[{"name": REPORT_NAME, "mimeType": "application/json", "buffer": report.encode()}]
        )
        _shows(page, REPORT_NAME)
        button = page.locator("button", has_text="b_nodoor: ").first
        button.hover()  # its hint holds the decided-by detail
        button.click()
        drain(app)
        _shows(page, f"b_nodoor ({LABEL} → no closed door)")
        _no_script_ran(page)
        assert (
            page.locator("iframe, script:not([src])").evaluate_all(
                "els => els.filter(e => (e.srcdoc || e.textContent || '').includes('__xss')).length"
            )
            == 0
        )
    finally:
        page.close()
        time.sleep(0.2)
