"""One background thread that runs the latest requested pipeline run, and only the latest.

GUI callbacks never compute: they call :meth:`Worker.submit` with a request (the scan and the
parameters wanted) and return. The worker wakes, takes the newest request, computes it with a
``cancelled`` callback that turns true as soon as a newer request arrives (the pipeline polls
it between stages), and applies the result only if no newer request came in meanwhile. A burst
of slider moves therefore costs at most one stale stage per move, and a superseded result is
never shown.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from rbcdd.pipeline import Cancelled

Req = TypeVar("Req")
Res = TypeVar("Res")

APPLIED_LOG_SIZE = 10_000
"""Applied generations remembered (for the tests' ordering checks)."""


@dataclass(frozen=True)
class WorkerStats:
    """Counters of what the worker did, for the status line and the tests.

    Attributes
    ----------
    submitted : requests received.
    computed : requests whose compute finished.
    applied : results applied (shown).
    superseded : results (or runs) dropped because a newer request arrived.
    failed : requests whose compute raised (reported through ``on_error``).
    """

    submitted: int = 0
    computed: int = 0
    applied: int = 0
    superseded: int = 0
    failed: int = 0


class Worker(Generic[Req, Res]):
    """Latest-wins executor of one request at a time, on one daemon thread.

    Parameters
    ----------
    compute : ``compute(request, cancelled) -> result``; runs on the worker thread, must poll
        ``cancelled()`` where it can stop early and then raise
        :class:`rbcdd.pipeline.Cancelled`.
    apply : ``apply(result, generation)``; runs on the worker thread, only for the newest
        request; it should show the result in short ``server.atomic()`` blocks, and call
        :meth:`note_applied` while it is sure the generation is still the newest.
    on_error : ``on_error(exc, request, generation)`` for a compute (or an apply) that raised
        anything other than :class:`~rbcdd.pipeline.Cancelled`; called only if that request is
        still the newest. The worker carries on either way.
    name : thread name.
    """

    def __init__(
        self,
        compute: Callable[[Req, Callable[[], bool]], Res],
        apply: Callable[[Res, int], object],
        on_error: Callable[[BaseException, Req, int], None],
        name: str = "rbcdd-app-worker",
    ) -> None:
        self._compute = compute
        self._apply = apply
        self._on_error = on_error
        self._cond = threading.Condition()
        self._pending: tuple[Req, int] | None = None
        self._latest = 0
        self._busy = False
        self._stopping = False
        self._stats = WorkerStats()
        self._applied_log: deque[tuple[int, int]] = deque(maxlen=APPLIED_LOG_SIZE)
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    @property
    def latest(self) -> int:
        """Generation of the newest request (0 before any)."""
        return self._latest

    @property
    def stats(self) -> WorkerStats:
        """A snapshot of the counters."""
        with self._cond:
            return self._stats

    def _count(self, **increments: int) -> None:
        # called with self._cond held
        s = self._stats
        self._stats = WorkerStats(**{k: getattr(s, k) + increments.get(k, 0) for k in vars(s)})

    def _failed(self, exc: Exception, request: Req, generation: int) -> None:
        """Count a failed run and report it, unless a newer request has made it moot."""
        with self._cond:
            self._count(failed=1)
        if self.is_current(generation):
            self._on_error(exc, request, generation)

    def submit(self, request: Req) -> int:
        """Record ``request`` as the newest and wake the worker; return its generation.

        Never blocks on a computation: a request still waiting is simply replaced.
        """
        with self._cond:
            if self._stopping:
                raise RuntimeError("worker is stopped")
            self._latest += 1
            if self._pending is not None:
                self._count(superseded=1)
            self._pending = (request, self._latest)
            self._count(submitted=1)
            self._cond.notify_all()
            return self._latest

    def note_applied(self, generation: int) -> None:
        """Record that ``generation`` is now on screen, with the newest generation at that time."""
        with self._cond:
            self._applied_log.append((generation, self._latest))

    @property
    def applied_log(self) -> tuple[tuple[int, int], ...]:
        """``(generation shown, newest generation requested then)`` per :meth:`note_applied`."""
        with self._cond:
            return tuple(self._applied_log)

    def is_current(self, generation: int) -> bool:
        """Whether ``generation`` is still the newest request."""
        return generation == self._latest and not self._stopping

    def wait_superseded(self, generation: int, timeout: float) -> bool:
        """Block up to ``timeout`` seconds for a request newer than ``generation``.

        Returns True as soon as one arrives (or the worker stops), False on timeout.
        """
        with self._cond:
            return self._cond.wait_for(
                lambda: self._latest != generation or self._stopping, timeout
            )

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until nothing is pending or running; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._busy, timeout)

    def stop(self, timeout: float = 10.0) -> None:
        """Cancel the current run, drop what is pending and join the thread."""
        with self._cond:
            self._stopping = True
            self._pending = None
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        """Whether the worker thread is still running."""
        return self._thread.is_alive()

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._pending is not None)
                if self._stopping:
                    self._busy = False
                    self._cond.notify_all()
                    return
                assert self._pending is not None
                request, generation = self._pending
                self._pending = None
                self._busy = True
            try:
                self._run_one(request, generation)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _run_one(self, request: Req, generation: int) -> None:
        try:
            result = self._compute(request, lambda: not self.is_current(generation))
        except Cancelled:
            with self._cond:
                self._count(superseded=1)
            return
        except Exception as exc:  # reported to the GUI, the worker carries on
            self._failed(exc, request, generation)
            return
        with self._cond:
            self._count(computed=1)
            # checked again here: a request may have arrived while the last stage ran
            if not self.is_current(generation):
                self._count(superseded=1)
                return
        try:
            self._apply(result, generation)
        except Exception as exc:  # a drawing bug must not kill the only worker thread
            self._failed(exc, request, generation)
            return
        with self._cond:
            self._count(applied=1)
