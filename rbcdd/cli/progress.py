"""A progress bar on stderr for the long commands (``generate``, ``eval``, ``sweep``, logs)."""

from __future__ import annotations

import math
import sys
import time
from typing import IO


class ProgressBar:
    """A progress bar on a stream (stderr by default), as a ``progress(done, total)`` callback.

    On a terminal it redraws one line in place, at most every ``min_interval_s``; otherwise
    (a log file, a pipe) it writes a line every ``step`` of the way (5% by default), so logs stay
    short.

    Parameters
    ----------
    label : what is being counted ("eval", "generate").
    unit : what each item is, for the rate ("scans", "frames").
    stream : where to write; default ``sys.stderr``.
    step : fraction of the total between lines when the stream is not a terminal.
    min_interval_s : least time between redraws on a terminal, seconds.
    """

    def __init__(
        self,
        label: str,
        stream: IO[str] | None = None,
        unit: str = "scans",
        step: float = 0.05,
        min_interval_s: float = 0.1,
    ) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self.step = step
        self.min_interval_s = min_interval_s
        self.t0 = time.perf_counter()
        self._last_draw = -math.inf
        self._last_step = -1
        self._finished = False

    def _text(self, done: int, total: int) -> str:
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.nan
        eta_s = "" if math.isnan(eta) or done >= total else f", ETA {_clock(eta)}"
        return f"{done}/{total} ({100 * done / total:.0f}%), {rate:.2f} {self.unit}/s{eta_s}"

    def __call__(self, done: int, total: int) -> None:
        """Report that ``done`` of ``total`` items are finished."""
        if total <= 0 or self._finished:
            return
        now = time.perf_counter()
        final = done >= total
        if self.tty:
            if not final and now - self._last_draw < self.min_interval_s:
                return
            width = 30
            filled = round(width * done / total)
            bar = "#" * filled + "-" * (width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {self._text(done, total)}\x1b[K")
            if final:
                self.stream.write("\n")
        else:
            k = math.floor(done / total / self.step + 1e-9)
            if k <= self._last_step and not (final and k > self._last_step):
                return
            self._last_step = k
            self.stream.write(f"{self.label}: {self._text(done, total)}\n")
        self._last_draw = now
        self._finished = final
        self.stream.flush()


def _clock(seconds: float) -> str:
    s = round(seconds)
    return (
        f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )
