"""Local worker processes for the detector: spawned (never forked), one BLAS thread each.

Forking a process that runs threads (Open3D, Dask, viser) can deadlock, so workers are spawned;
the workers already fill the cores, and OpenBLAS threads spinning against each other make small
matrix products tens of times slower, so each gets one. Workers ignore Ctrl-C: the parent
handles it and cancels what is queued.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def ignore_sigint() -> None:
    """Worker initializer: the parent handles Ctrl-C."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def process_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """``workers`` spawned processes with one BLAS thread each, shut down on exit (at once,
    cancelling what is queued, when the block raises)."""
    import multiprocessing

    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARS}
    os.environ.update(dict.fromkeys(BLAS_THREAD_VARS, "1"))  # inherited by the workers
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=ignore_sigint)
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    pool.shutdown(wait=True)
