"""Debian's chromium as the browser benchmarks and tests drive it through Playwright (never
``playwright install``: the system package, headless, with software WebGL)."""

from __future__ import annotations

CHROMIUM = "/usr/bin/chromium"
# headless, and none of the background traffic a closed network refuses (and CI has none of)
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
