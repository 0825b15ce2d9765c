"""Take the documentation's screenshots of the debugger (``make screenshots``).

Starts the app in this process on a free port, opens it in Debian's chromium (headless, through
Playwright, software WebGL), and saves ``docs/images/closed_door.png`` (the bundled office scan,
a real closed door) and ``docs/images/no_door.png`` (``capture0001.pcd``, none), each once the
verdict and the scene are drawn.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ROOT / "docs" / "images"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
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
    if not Path(CHROMIUM).exists():
        print(f"screenshots need {CHROMIUM}: apt-get install chromium", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from app.main import serve

    IMAGES.mkdir(parents=True, exist_ok=True)
    handle = serve(None, port=0, block=False)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(60_000)
            page.goto(handle.url)
            page.get_by_text("Verdict: CLOSED DOOR").wait_for()
            handle.app.wait_idle(60)
            page.get_by_role("tab", name="Verdict").click()
            _settle(page)
            page.screenshot(path=str(IMAGES / "closed_door.png"))
            page.get_by_role("tab", name="Scene").click()
            handle.app.load_source(handle.app._sources["capture0001.pcd"])
            page.get_by_text("Verdict: no closed door").wait_for()
            handle.app.wait_idle(60)
            page.get_by_role("tab", name="Verdict").click()
            _settle(page)
            page.screenshot(path=str(IMAGES / "no_door.png"))
            browser.close()
    finally:
        handle.stop()
    print(f"wrote {IMAGES / 'closed_door.png'} and {IMAGES / 'no_door.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
