"""The debugger under load: five browsers on one session while one of them moves a threshold
200 times in about ten seconds (the scenario of ``benchmarks/app_load.py``, which also measures
its times and memory). Afterwards the server still answers, every page shows the verdict of the
last value sent, the worker never showed a result after a newer one had been requested (its log
of applied generations only increases, each was the newest when drawn, and the last is the last
requested), and nothing failed.
"""

from __future__ import annotations

import itertools
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

from app.main import AppHandle, serve
from benchmarks.app_load import FIELD, N_CHANGES, OFFICE, drive

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def app() -> Iterator[AppHandle]:
    handle = serve(str(OFFICE), host="127.0.0.1", port=0, block=False)
    assert handle.app.wait_idle(60)
    yield handle
    handle.stop()


def test_five_pages_and_two_hundred_changes(browser: Any, app: AppHandle) -> None:
    run = drive(browser, app)
    assert not run.errors, run.errors
    final = run.final
    word = "Verdict: CLOSED DOOR" if run.known[final] else "Verdict: no closed door"
    for i, text in enumerate(run.headlines):
        assert word in text and f"rules.{FIELD} = {final:g}" in text, (i, text)
    with urllib.request.urlopen(app.url, timeout=10) as reply:
        assert reply.status == 200
    shown = app.app.shown
    assert shown is not None and shown.result.decision.closed_door is run.known[final]
    assert getattr(app.app.params.rules, FIELD) == final
    assert run.applied, "nothing was applied during the burst"
    gens = [g for g, _ in run.applied]
    assert all(a < b for a, b in itertools.pairwise(gens)), "applied out of order"
    stale = [(g, latest) for g, latest in run.applied if g != latest]
    assert not stale, f"results drawn after a newer request: {stale[:5]}"
    assert gens[-1] == run.latest, "the last request was not the last shown"
    # viser's page sends a control's updates at most every 50 ms (the newest wins), so some of
    # the 200 may merge before they leave the page; the last one must not be lost
    assert 0 < run.figures["requests_received"] <= N_CHANGES
