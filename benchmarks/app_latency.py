"""Latency of the visual debugger in a real browser: a control change to the updated verdict.

Run with ``python -m benchmarks.app_latency [--changes N] [--scan PATH]``. It starts the app
in-process on a free port, opens it in Debian's chromium (headless, through Playwright), waits
for the page to settle, then changes two thresholds one step at a time, back and forth: a
decision threshold (``rules.width_tol_m``: only the rules stage re-runs) and a segmentation
threshold (``segment.smoothness_deg``: segment, planes, extents and rules re-run). Each is
changed three ways: typed into the slider's number box, stepped with the arrow keys on the
slider's thumb, and dragged with the mouse (press on the thumb, a few moves about 30 ms apart
as a hand makes them, release).

The time is measured inside the page, from the edit to the moment the verdict panel shows the
run that change caused (a ``MutationObserver``), so it covers the websocket both ways, the
worker, the pipeline, the scene and panel updates and the browser's own work. The edit is the
``input`` event of the box, the ``keydown`` on the thumb, or for a drag the ``mouseup`` (the
table also gives, for drags, the time from the thumb's last value change, which comes a move
before the release). Runs that a drag's intermediate values caused are shown on the way; only
the run of the final value counts. The server-side share (pipeline plus layer planning) is
reported beside it. Prints a markdown table of medians over ``--changes`` changes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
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
TARGETS_MS = {"rules.width_tol_m": 150.0, "segment.smoothness_deg": 400.0}

_INSTRUMENT = """() => {
  window.__lat = {expect: null, t0: null, t1: null, seen: [], up: null, moved: null};
  const start = () => {
    const L = window.__lat;
    if (L.expect !== null && L.t0 === null) L.t0 = performance.now();
  };
  document.addEventListener('keydown', start, true);
  document.addEventListener('input', start, true);
  document.addEventListener('mouseup', () => { window.__lat.up = performance.now(); }, true);
  let last = null;
  const check = (records) => {
    const L = window.__lat;
    const now = performance.now();
    for (const r of records || []) {
      if (r.type === 'attributes' && r.attributeName === 'aria-valuenow') L.moved = now;
    }
    const h = document.querySelector('h3');
    const block = h && h.parentElement;
    const text = block ? block.textContent : '';
    if (text !== last) { last = text; L.seen.push([now, text]); }
    if (L.expect === null || L.t1 !== null) return;
    if (text.includes(L.expect)) L.t1 = now;
  };
  new MutationObserver(check).observe(document.body, {
    subtree: true, childList: true, characterData: true,
    attributes: true, attributeFilter: ['aria-valuenow']});
}"""

_FPS = """() => new Promise(done => {
  let n = 0; const t0 = performance.now();
  const tick = () => { n++; if (performance.now() - t0 < 1000) requestAnimationFrame(tick);
                       else done(n * 1000 / (performance.now() - t0)); };
  requestAnimationFrame(tick);
})"""


def _slider(page: Any, label: str) -> tuple[Any, Any]:
    """The thumb (keyboard-focusable) and the number box of the slider labelled ``label``."""
    import re

    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    root = page.locator(f"[id='{lab.get_attribute('for')}']")
    return root.get_by_role("slider"), root.locator("xpath=following-sibling::div//input").first


def _settle(page: Any, min_fps: float = 15.0, limit_s: float = 40.0) -> float:
    """Wait until the software renderer has finished its start-up work; return the frame rate."""
    deadline = time.monotonic() + limit_s
    fps = 0.0
    while time.monotonic() < deadline:
        fps = float(page.evaluate(_FPS))
        if fps >= min_fps:
            break
    return fps


DRAG_MOVES = 6
"""Mouse moves per drag."""
DRAG_MOVE_PX = 4
"""Pixels per move."""
DRAG_MOVE_MS = 30
"""Pause between moves (a hand's pointer events come some 30 ms apart)."""


def _expect(dotted: str, value: Any) -> str:
    """The part of the headline's run note that names the run a change to ``value`` caused."""
    return f"{dotted} = {value} ·"


def _drag(
    page: Any, handle: Any, thumb: Any, spec: Any, rightwards: bool
) -> tuple[float, float, float]:
    """Drag the thumb; return (ms from release, ms from the last value change, server ms)."""
    from app.panels import coerce

    section, name = spec.dotted.split(".")
    thumb.scroll_into_view_if_needed()
    box = thumb.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.evaluate(
        "() => { window.__lat = {...window.__lat, expect: null, t0: null, t1: null, seen: [], "
        "up: null, moved: null}; }"
    )
    page.mouse.move(x, y)
    page.mouse.down()
    sign = 1 if rightwards else -1
    for k in range(1, DRAG_MOVES + 1):
        page.wait_for_timeout(DRAG_MOVE_MS)
        page.mouse.move(x + sign * k * DRAG_MOVE_PX, y)
    page.mouse.up()
    final = coerce(spec, float(thumb.get_attribute("aria-valuenow")))
    expect = _expect(spec.dotted, final)
    page.wait_for_function(
        "e => window.__lat.seen.some(([, text]) => text.includes(e))", arg=expect, timeout=60_000
    )
    seen, up, moved = page.evaluate(
        "() => [window.__lat.seen, window.__lat.up, window.__lat.moved]"
    )
    t1 = next(t for t, text in seen if expect in text)
    handle.app.wait_idle(30)
    shown = handle.app.shown
    assert getattr(getattr(handle.app.params, section), name) == final, "drag lost its last value"
    server = float(shown.compute_ms) if shown is not None else float("nan")
    # a run shown before the release (the last moves did not change the value) counts as 0
    return max(0.0, float(t1) - float(up)), max(0.0, float(t1) - float(moved)), server


def measure(
    page: Any, handle: Any, dotted: str, changes: int, how: str
) -> tuple[list[float], list[float], list[float]]:
    """Browser-observed and server-side milliseconds of ``changes`` changes.

    ``how`` is "typed" (one step typed into the slider's number box), "keys" (one arrow-key
    step on its thumb) or "drag" (a mouse drag of the thumb over several steps, alternately
    right and left). Returns the milliseconds from the edit (for a drag: the release), for a
    drag also from the thumb's last value change (empty otherwise), and the server's share.
    """
    from app.panels import coerce, control_specs

    spec = next(s for s in control_specs() if s.dotted == dotted)
    assert spec.step is not None and spec.lo is not None and spec.hi is not None
    section, name = dotted.split(".")
    page.get_by_role("tab", name="Parameters").click()
    thumb, box = _slider(page, name)
    browser_ms: list[float] = []
    last_change_ms: list[float] = []
    server_ms: list[float] = []
    if how == "drag":
        current = getattr(getattr(handle.app.params, section), name)
        first_right = current < (spec.lo + spec.hi) / 2
        for i in range(changes):
            up_ms, moved_ms, s_ms = _drag(page, handle, thumb, spec, first_right == (i % 2 == 0))
            browser_ms.append(up_ms)
            last_change_ms.append(moved_ms)
            server_ms.append(s_ms)
            page.wait_for_timeout(300)
        return browser_ms, last_change_ms, server_ms
    for i in range(changes):
        current = getattr(getattr(handle.app.params, section), name)
        key, sign = ("ArrowRight", 1) if i % 2 == 0 else ("ArrowLeft", -1)
        value = coerce(spec, current + sign * spec.step)
        expect = _expect(dotted, value)
        if how == "keys":
            thumb.focus()
        page.evaluate(
            "e => { window.__lat = {...window.__lat, expect: e, t0: null, t1: null}; }", expect
        )
        if how == "keys":
            thumb.press(key)
        else:
            box.fill(f"{value:g}")
        page.wait_for_function("() => window.__lat.t1 !== null", timeout=60_000)
        t0, t1 = page.evaluate("() => [window.__lat.t0, window.__lat.t1]")
        browser_ms.append(float(t1) - float(t0))
        handle.app.wait_idle(30)
        shown = handle.app.shown
        server_ms.append(float(shown.compute_ms) if shown is not None else float("nan"))
        page.wait_for_timeout(300)
    return browser_ms, last_change_ms, server_ms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--changes", type=int, default=10, help="slider steps per control (default 10)"
    )
    parser.add_argument(
        "--scan", default=str(ROOT / "assets" / "real" / "office1.pcd"), help="a 640x480 scan"
    )
    parser.add_argument(
        "--width", type=int, default=1280, help="browser viewport width (default 1280)"
    )
    parser.add_argument(
        "--height", type=int, default=800, help="browser viewport height (default 800)"
    )
    args = parser.parse_args(argv)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("the app benchmark needs Playwright: pip install playwright", file=sys.stderr)
        return 2
    if not Path(CHROMIUM).exists():
        print(f"the app benchmark needs {CHROMIUM}: apt-get install chromium", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from app.server import serve

    handle = serve(args.scan, port=0, block=False)
    rows = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.set_default_timeout(60_000)
            page.goto(handle.url)
            page.locator("h3", has_text="Verdict:").wait_for()
            handle.app.wait_idle(60)
            fps = _settle(page)
            page.evaluate(_INSTRUMENT)
            for how in ("typed", "keys", "drag"):
                for dotted in TARGETS_MS:
                    b_ms, m_ms, s_ms = measure(page, handle, dotted, args.changes, how)
                    rows.append((dotted, how, b_ms, m_ms, s_ms))
            browser.close()
    finally:
        handle.stop()
    scan = Path(args.scan).name
    print(f"\nApp latency on {scan}: {args.width}x{args.height} viewport, headless chromium")
    print(f"(software WebGL), {fps:.0f} fps idle rendering; medians of {args.changes} changes\n")
    print(
        "| control change | input | stages re-run | on screen ms | p90 ms | "
        "from last value ms | server ms | target |"
    )
    print("|---|---|---|---|---|---|---|---|")
    inputs = {"typed": "number box", "keys": "slider keys", "drag": "mouse drag (release)"}
    for dotted, how, b_ms, m_ms, s_ms in rows:
        stages = "rules" if dotted.startswith("rules.") else "segment → rules"
        p90 = sorted(b_ms)[max(0, round(0.9 * len(b_ms)) - 1)]
        moved = f"{statistics.median(m_ms):.0f}" if m_ms else "–"
        print(
            f"| {dotted} | {inputs[how]} | {stages} | {statistics.median(b_ms):.0f} | {p90:.0f} | "
            f"{moved} | {statistics.median(s_ms):.0f} | < {TARGETS_MS[dotted]:.0f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
