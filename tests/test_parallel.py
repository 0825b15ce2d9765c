"""Tests of rbcdd.parallel: the spawned workers the detector and the evaluation run on."""

from __future__ import annotations

import os
import signal

from rbcdd.parallel import BLAS_THREAD_VARS, process_pool


def _worker_state() -> tuple[int, dict[str, str | None]]:
    return int(signal.getsignal(signal.SIGINT)), {k: os.environ.get(k) for k in BLAS_THREAD_VARS}


def test_workers_leave_ctrl_c_to_the_parent_and_run_one_blas_thread() -> None:
    before = {k: os.environ.get(k) for k in BLAS_THREAD_VARS}
    handler_before = signal.getsignal(signal.SIGINT)
    with process_pool(1) as pool:
        handler, env = pool.submit(_worker_state).result(timeout=120)
    # a Ctrl-C at a terminal reaches the whole process group: the workers ignore it, and the
    # parent cancels what is queued and keeps what finished
    assert handler == int(signal.SIG_IGN)
    assert env == dict.fromkeys(BLAS_THREAD_VARS, "1")
    assert {k: os.environ.get(k) for k in BLAS_THREAD_VARS} == before, "the parent's is restored"
    assert signal.getsignal(signal.SIGINT) == handler_before, "the parent's is left alone"
