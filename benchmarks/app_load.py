"""Load on the debugger: five browsers on one session while one of them moves a threshold 200
times in about ten seconds.

Run with ``python -m benchmarks.app_load``. Bounded and local: one app on 127.0.0.1 (a free
port), five Playwright pages of Debian's chromium, 200 changes of ``rules.width_tol_m`` made by
a script inside one page on that page's control (its number box, as a user types), at 20 per
second. viser's browser side sends GUI updates at most every 50 ms (newest wins), so a busy
page merges some; the figures say how many arrived, how many results were shown, and the
server process's resident memory before and after. ``tests/test_app_load.py`` runs the same
scenario (:func:`drive`) and checks its behaviour: every page ends on the last value's verdict,
no result is drawn after a newer one was requested, nothing fails.
"""

from __future__ import annotations

import gc
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS

ROOT = Path(__file__).resolve().parent.parent
OFFICE = ROOT / "assets" / "real" / "office1.pcd"
N_PAGES = 5
N_CHANGES = 200
SEND_SECONDS = 10.0
N_WARMUP = 20
FIELD = "width_tol_m"
TIMEOUT_MS = 45_000

SENDER_JS = """
async (input, [values, seconds]) => {
    // the native setter plus an input event is what typing does to a React-controlled box
    const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    const t0 = performance.now();
    for (let i = 0; i < values.length; i++) {
        const wait = t0 + (i * seconds * 1000) / values.length - performance.now();
        if (wait > 0) await new Promise((done) => setTimeout(done, wait));
        setter.call(input, values[i]);
        input.dispatchEvent(new Event("input", { bubbles: true }));
    }
    return (performance.now() - t0) / 1000;
}
"""
"""Types the values into one control from inside the page, on a schedule (a user's script)."""


def rss_kb() -> int:
    """Resident memory of this process (the server runs in it), kB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def verdicts(values: list[float]) -> dict[float, bool]:
    """Whether office1 shows a closed door for each value of ``rules.width_tol_m``."""
    from rbcdd.io import load_scan
    from rbcdd.params import Params
    from rbcdd.pipeline import Pipeline

    pipe = Pipeline(load_scan(OFFICE))
    return {v: pipe.run(Params().replace(f"rules.{FIELD}", v)).decision.closed_door for v in values}


@dataclass
class LoadRun:
    """What one run of the scenario saw.

    Attributes
    ----------
    final : the last value sent; ``known`` says whether each value shows a closed door.
    headlines : each page's headline text at the end.
    applied : the worker's log of ``(generation applied, newest generation then)`` during the
        burst; ``latest`` the newest generation at the end.
    errors : page errors, red notifications and failed runs.
    figures : counts, times and memory, for people.
    """

    final: float
    known: dict[float, bool]
    headlines: list[str] = field(default_factory=list)
    applied: list[tuple[int, int]] = field(default_factory=list)
    latest: int = 0
    errors: list[str] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)


def _control(page: Any, label: str) -> Any:
    import re

    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    target = page.locator(f"[id='{lab.get_attribute('for')}']")
    if "Slider" in (target.get_attribute("class") or ""):
        return target.locator("xpath=following-sibling::div//input").first
    return target


def drive(browser: Any, handle: Any) -> LoadRun:
    """Run the scenario on a running app (``handle``) with a Playwright ``browser``."""
    known = verdicts([0.2, 0.19, 0.01, 0.02, 0.04, 0.06])
    no_door = sorted(v for v, door in known.items() if not door)
    if not no_door:
        raise RuntimeError("no value of width_tol_m flips office1's verdict")
    final = no_door[0]  # the last value sent, used nowhere before it
    # the burst alternates door / no door, so a stale result would show the wrong verdict
    between = [0.2, no_door[1] if len(no_door) > 1 else 0.19]
    values = [between[i % 2] for i in range(N_CHANGES - 1)] + [final]
    warmup = [0.19 if i % 2 else 0.2 for i in range(N_WARMUP)]
    run = LoadRun(final, known)
    app = handle.app
    pages = []
    for i in range(N_PAGES):
        pg = browser.new_page(viewport={"width": 480, "height": 320})
        pg.set_default_timeout(TIMEOUT_MS)
        pg.on("pageerror", lambda exc, i=i: run.errors.append(f"page {i}: {exc}"))
        pg.goto(handle.url)
        pages.append(pg)
    try:
        for pg in pages:
            pg.get_by_text("Verdict: CLOSED DOOR").wait_for()
        sender = pages[0]
        sender.get_by_role("tab", name="Parameters").click()
        box = _control(sender, FIELD)

        def send(vals: list[float], seconds: float) -> float:
            return float(box.evaluate(SENDER_JS, [[f"{v:g}" for v in vals], seconds]))

        def settle(value: float) -> None:
            cause = f"rules.{FIELD} = {value:g}"
            for pg in pages:
                pg.wait_for_function(
                    "t => document.body.innerText.includes(t)", arg=cause, timeout=TIMEOUT_MS
                )
            app.wait_idle(60)

        send(warmup, 1.0)
        settle(warmup[-1])
        gc.collect()
        rss_before = rss_kb()
        notices_before = len(app.notices)
        stats_before = app.worker.stats
        first_gen = app.worker.latest + 1
        t0 = time.monotonic()
        send_s = send(values, SEND_SECONDS)
        settle(final)
        duration_s = time.monotonic() - t0
        run.headlines = [
            pg.locator("h3", has_text="Verdict:").first.locator("xpath=..").inner_text()
            for pg in pages
        ]
        run.applied = [(g, newest) for g, newest in app.worker.applied_log if g >= first_gen]
        run.latest = app.worker.latest
        stats = app.worker.stats
        red = [n for n in app.notices[notices_before:] if n.color == "red"]
        run.errors += [f"notice: {n.title}: {n.body}" for n in red]
        if stats.failed > stats_before.failed:
            run.errors.append(f"worker: {stats.failed - stats_before.failed} failed runs")
    finally:
        for pg in pages:
            pg.close()
    gc.collect()
    time.sleep(0.5)
    rss_after = rss_kb()
    run.figures = {
        "pages": N_PAGES,
        "changes_sent": N_CHANGES,
        "send_seconds": round(send_s, 2),
        "duration_seconds": round(duration_s, 2),
        "requests_received": stats.submitted - stats_before.submitted,
        "results_shown": stats.applied - stats_before.applied,
        "superseded": stats.superseded - stats_before.superseded,
        "errors": len(run.errors),
        "rss_before_mb": round(rss_before / 1024, 1),
        "rss_after_mb": round(rss_after / 1024, 1),
        "rss_change_pct": round(100.0 * (rss_after - rss_before) / rss_before, 1),
    }
    return run


def main(argv: list[str] | None = None) -> int:
    del argv
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("the load benchmark needs Playwright: pip install playwright", file=sys.stderr)
        return 2
    if not Path(CHROMIUM).exists():
        print(f"the load benchmark needs {CHROMIUM}: apt-get install chromium", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from app.main import serve

    handle = serve(str(OFFICE), port=0, block=False)
    try:
        handle.app.wait_idle(60)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            run = drive(browser, handle)
            browser.close()
    finally:
        handle.stop()
    f = run.figures
    print(
        f"\nApp load: {f['pages']} pages, {f['changes_sent']} changes sent over "
        f"{f['send_seconds']} s; {f['requests_received']} reached the server, "
        f"{f['results_shown']} results shown, {f['superseded']} superseded, "
        f"{f['errors']} errors; all settled after {f['duration_seconds']} s"
    )
    print(
        f"server memory {f['rss_before_mb']} MB before, {f['rss_after_mb']} MB after "
        f"({f['rss_change_pct']:+.1f}%)"
    )
    print(json.dumps(f))
    return 1 if run.errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
