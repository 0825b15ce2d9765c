"""Shared fixtures: Debian's chromium, driven by Playwright, for the browser tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One chromium per test module (never ``playwright install``: the Debian package)."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing: apt-get install chromium (make browser-deps)")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="session")
def door_drive_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The short drive of ``logs.door_drive`` (two closed doors and a half-open one), made once
    for every test that runs the detector over a whole drive."""
    from logs import door_drive

    return door_drive(tmp_path_factory.mktemp("door_drive"))
