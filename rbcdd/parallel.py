"""Local worker processes for the detector: spawned (never forked), one BLAS thread each.

Forking a process that runs threads (Open3D, Dask, viser) can deadlock, so workers are spawned;
the workers already fill the cores, and OpenBLAS threads spinning against each other make small
matrix products tens of times slower, so each gets one. Workers ignore Ctrl-C: the parent
handles it and cancels what is queued.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

import numpy as np

K = TypeVar("K")
R = TypeVar("R")

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def ignore_sigint() -> None:
    """Worker initializer: the parent handles Ctrl-C; freed memory is kept for reuse
    (:func:`reuse_freed_memory`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    reuse_freed_memory()


REUSE_BELOW_BYTES = 32 << 20
"""Blocks up to this size are served from memory malloc keeps (glibc's largest mmap threshold
on 64-bit systems)."""


def reuse_freed_memory() -> bool:
    """Ask glibc's malloc to keep the memory of freed arrays for the next ones, rather than
    handing it back to the system and getting fresh pages (each a page fault, zeroed by the
    kernel) for every frame: a stream of 640 x 480 frames allocates the same few arrays of a
    few megabytes each time. Returns whether it could (False where malloc is not glibc's).

    The memory kept is the largest the process used at once, which it holds anyway at its peak.
    """
    import ctypes

    try:
        # the symbols already loaded (no library search: it runs ldconfig, at every start-up)
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(mallopt(m_mmap_threshold, REUSE_BELOW_BYTES)) and bool(
        mallopt(m_trim_threshold, 8 * REUSE_BELOW_BYTES)
    )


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


def ordered_map(
    fn: Callable[..., R],
    jobs: Iterable[tuple[K, tuple[Any, ...]]],
    workers: int,
    in_flight: int,
) -> Iterator[tuple[K, R]]:
    """``fn(*args)`` for each ``(key, args)`` of ``jobs`` on ``workers`` spawned processes
    (:func:`process_pool`), given back in the jobs' order as ``(key, result)``.

    Jobs are drawn one at a time, and each is drawn only once at most ``in_flight`` of those
    drawn before are still unanswered: a job may depend on the results given back before it
    was drawn, and memory holds a few jobs whatever their number. When drawing a job raises
    (a log that breaks off part-way), the jobs in flight are given back first, then the
    error goes on. A consumer that stops early cancels what is queued.

    Parameters
    ----------
    fn : a picklable function (module-level), run in the workers.
    jobs : ``(key, args)`` pairs; ``key`` stays here and comes back with ``fn(*args)``.
    workers : processes.
    in_flight : jobs left unanswered when the next is drawn (0: one at a time).
    """
    pending: collections.deque[tuple[K, Future[R]]] = collections.deque()
    source = iter(jobs)
    with process_pool(workers) as pool:
        while True:
            try:
                key, args = next(source)
            except StopIteration:
                break
            except Exception:
                while pending:
                    done, fut = pending.popleft()
                    yield done, fut.result()
                raise
            pending.append((key, pool.submit(fn, *args)))
            while len(pending) > in_flight:
                done, fut = pending.popleft()
                yield done, fut.result()
        while pending:
            done, fut = pending.popleft()
            yield done, fut.result()


SHARED_MIN_BYTES = 1 << 20
"""Arrays at least this large go to the workers through shared memory (:class:`SharedSlots`)
rather than through the pool's pipe."""


@dataclasses.dataclass(frozen=True)
class SharedArray:
    """Where an array waits in shared memory for a worker (:meth:`SharedSlots.put`).

    Attributes
    ----------
    name : the shared-memory block.
    shape, dtype : the array's (``dtype`` as ``np.dtype.str``).
    """

    name: str
    shape: tuple[int, ...]
    dtype: str

    def array(self) -> Any:
        """The array, a view of the block (which this process keeps attached): valid until the
        block is written again, so whoever reads it copies what it keeps."""
        block = _attached(self.name)
        return np.ndarray(self.shape, dtype=np.dtype(self.dtype), buffer=block.buf)


_ATTACHED: collections.OrderedDict[str, Any] = collections.OrderedDict()
_MAX_ATTACHED = 16


def _attached(name: str) -> Any:
    """The shared-memory block ``name``, attached once per process (the few most recent kept)."""
    from multiprocessing import shared_memory

    block = _ATTACHED.get(name)
    if block is None:
        block = shared_memory.SharedMemory(name=name)
        _ATTACHED[name] = block
        while len(_ATTACHED) > _MAX_ATTACHED:
            _, old = _ATTACHED.popitem(last=False)
            with contextlib.suppress(BufferError):  # a view of it still alive: left mapped
                old.close()
    return block


class SharedSlots:
    """A ring of shared-memory blocks that carry large arrays to worker processes: one copy
    into the block here, none through the pool's pipe, and the worker reads it in place.

    Slot ``k % n`` carries the ``k``-th array put, so a block is written again ``n`` puts
    later: the caller keeps at most ``n`` of them in use (:func:`ordered_map` with
    ``in_flight = n - 1``). A block grows when an array does not fit. :meth:`close` releases
    them all.
    """

    def __init__(self, n: int) -> None:
        self._blocks: list[Any] = [None] * max(1, n)
        self._next = 0

    def put(self, array: Any) -> SharedArray:
        """``array`` copied into the next slot, and where it is."""
        from multiprocessing import shared_memory

        array = np.ascontiguousarray(array)
        slot = self._next
        self._next = (slot + 1) % len(self._blocks)
        block = self._blocks[slot]
        if block is None or block.size < array.nbytes:
            if block is not None:
                block.close()
                block.unlink()
            block = shared_memory.SharedMemory(create=True, size=max(1, array.nbytes))
            self._blocks[slot] = block
        np.ndarray(array.shape, dtype=array.dtype, buffer=block.buf)[...] = array
        return SharedArray(block.name, array.shape, array.dtype.str)

    def close(self) -> None:
        """Release every block (a worker still reading one keeps its own mapping)."""
        for i, block in enumerate(self._blocks):
            if block is not None:
                block.close()
                with contextlib.suppress(FileNotFoundError):
                    block.unlink()
                self._blocks[i] = None
