"""Latency of the visual debugger in a real browser: a control change to the updated verdict.

Run with ``python -m benchmarks.app_latency [--changes N] [--scan PATH]``. It starts the app
in-process on a free port, opens it in Debian's chromium (headless, through Playwright), waits
for the page to settle, then changes two thresholds back and forth: a decision threshold
(``rules.width_tol_m``: only the rules stage re-runs) and a segmentation threshold
(``segment.smoothness_deg``: segment, planes, extents and rules re-run). Each is changed three
ways: one step typed into the slider's number box, one step with an arrow key on the slider's
thumb, and a mouse drag of the thumb (press on it, six moves of 4 px some 30 ms apart as a
hand makes them, release).

Times are taken inside the page. The start is the browser's timestamp of the edit's event (the
box's ``input``, the thumb's ``keydown``, or a drag's ``mouseup``), so input waiting for a busy
page counts. "In the DOM" is when the headline's run note names the run the change caused (a
``MutationObserver``); "on screen" is the next animation frame after that, which the browser
only starts once the frame holding the new text has been drawn: when the same batch of updates
also changed the 3D scene, that frame waits for the software WebGL renderer. For a drag, the
runs its intermediate values caused show on the way; only the run of the final value counts,
and the table also gives the time from the thumb's last value change (a move before the
release). The server's share (pipeline plus layer planning) is reported beside it. Prints a
markdown table of medians over ``--changes`` changes; the page rests 300 ms between changes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS

ROOT = Path(__file__).resolve().parent.parent
TARGETS_MS = {"rules.width_tol_m": 150.0, "segment.smoothness_deg": 400.0}
REST_MS = 300
"""Pause between two changes."""
DRAG_MOVES = 6
"""Mouse moves per drag."""
DRAG_MOVE_PX = 4
"""Pixels per move."""
DRAG_MOVE_MS = 30
"""Pause between moves (a hand's pointer events come some 30 ms apart)."""

# window.__lat: `edit` (timestamp of the first keydown / input after `armed`), `up` (of the last
# mouseup), `moved` (last change of a slider thumb's value), and `seen`: one [DOM time, text,
# next frame's time] per new text of the headline block.
_INSTRUMENT = """() => {
  window.__lat = {armed: false, edit: null, up: null, moved: null, seen: []};
  const edit = (e) => {
    const L = window.__lat;
    if (L.armed && L.edit === null) L.edit = e.timeStamp;
  };
  document.addEventListener('keydown', edit, true);
  document.addEventListener('input', edit, true);
  document.addEventListener('mouseup', (e) => { window.__lat.up = e.timeStamp; }, true);
  let last = null;
  new MutationObserver((records) => {
    const L = window.__lat;
    const now = performance.now();
    for (const r of records) if (r.attributeName === 'aria-valuenow') L.moved = now;
    const h = document.querySelector('h3');
    const text = h && h.parentElement ? h.parentElement.textContent : '';
    if (text === last) return;
    last = text;
    const entry = [now, text, null];
    L.seen.push(entry);
    requestAnimationFrame(() => { entry[2] = performance.now(); });
  }).observe(document.body, {
    subtree: true, childList: true, characterData: true,
    attributes: true, attributeFilter: ['aria-valuenow']});
}"""

_RESET = """() => { window.__lat = {...window.__lat, armed: true, edit: null, up: null,
                                  moved: null, seen: []}; }"""

_FPS = """() => new Promise(done => {
  let n = 0; const t0 = performance.now();
  const tick = () => { n++; if (performance.now() - t0 < 1000) requestAnimationFrame(tick);
                       else done(n * 1000 / (performance.now() - t0)); };
  requestAnimationFrame(tick);
})"""


@dataclass
class Sample:
    """One change: milliseconds from its start to the verdict on screen and in the DOM.

    ``from_value_ms`` is, for drags, from the thumb's last value change to on screen.
    """

    screen_ms: float
    dom_ms: float
    from_value_ms: float | None
    server_ms: float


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


def _expect(dotted: str, value: Any) -> str:
    """The part of the headline's run note that names the run a change to ``value`` caused."""
    return f"{dotted} = {value} ·"


def _collect(page: Any, handle: Any, expect: str, start: str) -> Sample:
    """Wait for the run named ``expect`` on screen; time it from ``window.__lat[start]``."""
    page.wait_for_function(
        "e => window.__lat.seen.some(([, text, frame]) => text.includes(e) && frame !== null)",
        arg=expect,
        timeout=60_000,
    )
    lat = page.evaluate("() => window.__lat")
    dom, _, frame = next(entry for entry in lat["seen"] if expect in entry[1])
    t0 = float(lat[start])
    handle.app.wait_idle(30)
    shown = handle.app.shown
    moved = lat["moved"]
    return Sample(
        # a drag's final run can be on screen before the release (its last moves changed
        # nothing); that counts as 0
        screen_ms=max(0.0, float(frame) - t0),
        dom_ms=max(0.0, float(dom) - t0),
        from_value_ms=None if start != "up" or moved is None else float(frame) - float(moved),
        server_ms=float(shown.compute_ms) if shown is not None else float("nan"),
    )


def _drag(page: Any, handle: Any, thumb: Any, spec: Any, rightwards: bool) -> Sample:
    """Drag the thumb by ``DRAG_MOVES`` moves, then time the run of the value it ends on."""
    from app.panels import coerce

    section, name = spec.dotted.split(".")
    thumb.scroll_into_view_if_needed()
    box = thumb.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.evaluate(_RESET)
    page.mouse.move(x, y)
    page.mouse.down()
    sign = 1 if rightwards else -1
    for k in range(1, DRAG_MOVES + 1):
        page.wait_for_timeout(DRAG_MOVE_MS)
        page.mouse.move(x + sign * k * DRAG_MOVE_PX, y)
    page.mouse.up()
    final = coerce(spec, float(thumb.get_attribute("aria-valuenow")))
    sample = _collect(page, handle, _expect(spec.dotted, final), "up")
    assert getattr(getattr(handle.app.params, section), name) == final, "drag lost its last value"
    return sample


def measure(page: Any, handle: Any, dotted: str, changes: int, how: str) -> list[Sample]:
    """``changes`` changes of the slider ``dotted``, each timed.

    ``how`` is "typed" (one step typed into the slider's number box), "keys" (one arrow-key
    step on its thumb) or "drag" (a mouse drag of the thumb over several steps); the changes
    go alternately up and down.
    """
    from app.panels import coerce, control_specs

    spec = next(s for s in control_specs() if s.dotted == dotted)
    assert spec.step is not None and spec.lo is not None and spec.hi is not None
    section, name = dotted.split(".")
    page.get_by_role("tab", name="Parameters").click()
    thumb, box = _slider(page, name)
    samples: list[Sample] = []
    first_up = getattr(getattr(handle.app.params, section), name) < (spec.lo + spec.hi) / 2
    for i in range(changes):
        up = first_up == (i % 2 == 0)
        if how == "drag":
            samples.append(_drag(page, handle, thumb, spec, up))
        else:
            current = getattr(getattr(handle.app.params, section), name)
            value = coerce(spec, current + (spec.step if up else -spec.step))
            if how == "keys":
                thumb.focus()
            page.evaluate(_RESET)
            if how == "keys":
                thumb.press("ArrowRight" if up else "ArrowLeft")
            else:
                box.fill(f"{value:g}")
            samples.append(_collect(page, handle, _expect(dotted, value), "edit"))
        page.wait_for_timeout(REST_MS)
    return samples


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.0f}" if values else "–"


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
    from app.main import serve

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
                    rows.append((dotted, how, measure(page, handle, dotted, args.changes, how)))
            browser.close()
    finally:
        handle.stop()
    scan = Path(args.scan).name
    print(f"\nApp latency on {scan}: {args.width}x{args.height} viewport, headless chromium")
    print(f"(software WebGL), {fps:.0f} fps idle rendering; medians of {args.changes} changes\n")
    print(
        "| control change | input | stages re-run | on screen ms | p90 ms | in DOM ms | "
        "from last value ms | server ms | target |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    inputs = {"typed": "number box", "keys": "slider keys", "drag": "mouse drag (release)"}
    for dotted, how, samples in rows:
        stages = "rules" if dotted.startswith("rules.") else "segment → rules"
        screen = sorted(x.screen_ms for x in samples)
        p90 = screen[max(0, round(0.9 * len(screen)) - 1)]
        moved = [x.from_value_ms for x in samples if x.from_value_ms is not None]
        print(
            f"| {dotted} | {inputs[how]} | {stages} | {_median(screen)} | {p90:.0f} | "
            f"{_median([x.dom_ms for x in samples])} | {_median(moved)} | "
            f"{_median([x.server_ms for x in samples])} | < {TARGETS_MS[dotted]:.0f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
