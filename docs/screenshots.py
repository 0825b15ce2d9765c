"""Take the documentation's screenshots of the debugger (``make screenshots``).

Starts the app in this process on a free port, opens it in Debian's chromium (headless, through
Playwright, software WebGL), and saves ``docs/images/closed_door.png`` (the bundled office scan,
a real closed door) and ``docs/images/no_door.png`` (``capture0001.pcd``, none), each once the
verdict and the scene are drawn; then records a short simulated drive (``rbcdd.synth.record``)
as a ROS1 bag in a temporary folder, opens it, and saves ``docs/images/timeline.png``: the
Timeline tab once the strip's pass has ended, on the best frame of a closed door's track
chosen in the door map.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ROOT / "docs" / "images"
VIEWPORT = {"width": 1280, "height": 800}


def _settle(page: Any) -> None:
    buttons = page.locator(".mantine-Notification-closeButton")
    for _ in range(buttons.count()):
        buttons.first.click()
    page.wait_for_timeout(2000)  # a few frames of the software renderer


def main() -> int:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("screenshots need Playwright: pip install playwright", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS

    if not Path(CHROMIUM).exists():
        print(f"screenshots need {CHROMIUM}: apt-get install chromium", file=sys.stderr)
        return 2
    from app.main import serve

    IMAGES.mkdir(parents=True, exist_ok=True)
    handle = serve(None, port=0, block=False)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(60_000)
            page.goto(handle.url)
            page.get_by_text("Verdict: CLOSED DOOR").first.wait_for()
            handle.app.wait_idle(60)
            page.get_by_role("tab", name="Verdict").click()
            _settle(page)
            page.screenshot(path=str(IMAGES / "closed_door.png"))
            page.get_by_role("tab", name="Scene").click()
            handle.app.load_source(handle.app._sources["capture0001.pcd"])
            page.get_by_text("Verdict: no closed door").first.wait_for()
            handle.app.wait_idle(60)
            page.get_by_role("tab", name="Verdict").click()
            _settle(page)
            page.screenshot(path=str(IMAGES / "no_door.png"))
            browser.close()
    finally:
        handle.stop()
    timeline(serve)
    names = ("closed_door.png", "no_door.png", "timeline.png")
    print("wrote " + ", ".join(str(IMAGES / n) for n in names))
    return 0


def timeline(serve: Any) -> None:
    """The Timeline tab on a drive past two closed doors and an open one."""
    from playwright.sync_api import sync_playwright

    from app.doors import track_label
    from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS
    from rbcdd.synth.drive import random_drive
    from rbcdd.synth.record import write_drive

    drive = random_drive(5, 3, camera_rate_hz=3.0, states=("closed", "open", "closed"))
    with tempfile.TemporaryDirectory(prefix="rbcdd-shots-") as tmp:
        bag = write_drive(Path(tmp) / "corridor", drive, depth="image")
        handle = serve(str(bag), port=0, block=False)
        try:
            tl = handle.app.timeline
            deadline = time.monotonic() + 300
            while not (tl.strip_complete() and tl.doors.tracks) and time.monotonic() < deadline:
                time.sleep(0.5)
            closed = [t for t in tl.doors.tracks if t["state"] == "closed"]
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 1000})
                page.set_default_timeout(60_000)
                page.goto(handle.url)
                page.locator("h3", has_text="Verdict:").first.wait_for()
                page.get_by_role("tab", name="Timeline").click()
                if closed:
                    tl.doors.pick.value = track_label(closed[-1])
                    page.get_by_text(f"corridor.bag #{closed[-1]['best_frame']} ").first.wait_for()
                handle.app.wait_idle(60)
                _settle(page)
                page.screenshot(path=str(IMAGES / "timeline.png"))
                browser.close()
        finally:
            handle.stop()


if __name__ == "__main__":
    raise SystemExit(main())
