"""Executors: run tasks serially, on local processes, or on a Dask cluster.

A worker loads or simulates a scan, runs :class:`rbcdd.pipeline.Pipeline` once per parameter
set (sharing its stage cache) and returns :class:`~rbcdd.eval.records.EvalRecord` objects;
whole clouds never travel between processes. The pipeline is deterministic (RANSAC is seeded),
so the records are the same whichever executor ran them; only the timings differ.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rbcdd.errors import ParamError, RbcddError
from rbcdd.parallel import BLAS_THREAD_VARS, ignore_sigint
from rbcdd.params import Params

if TYPE_CHECKING:
    from rbcdd.scan import Scan

from rbcdd.eval.dataset import EvalTask, truth_from_sidecar
from rbcdd.eval.records import EvalRecord, error_message, failed_record, record_from_result

DASK_CONNECT_TIMEOUT_S = 10.0
"""How long :func:`run_tasks` waits for a Dask scheduler before giving up, seconds."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped :func:`run_tasks`; ``finished`` holds what had finished, in task-id order
    (as :func:`run_tasks` returns it), of ``planned`` tasks."""

    def __init__(self, finished: list[list[EvalRecord]], planned: int) -> None:
        super().__init__(f"{len(finished)} of {planned} scans finished")
        self.finished = finished
        self.planned = planned


Progress = Callable[[int, int], None]
"""``progress(done, total)``, called as scans finish (``done`` counts scans, 1-based)."""


def _load(task: EvalTask) -> Scan:
    from rbcdd.io import load_scan, make_scan

    if task.path is not None:
        return load_scan(task.path)
    from rbcdd.synth import simulate

    assert task.sample is not None
    points, side = simulate(task.sample)
    heading = side.get("heading_deg")
    return make_scan(
        points,
        frame=side.get("frame", "body"),
        heading_deg=heading,
        heading_source="sidecar" if heading is not None else None,
        sidecar=side,
    )


def run_task(task: EvalTask, params_list: Sequence[Params]) -> list[EvalRecord]:
    """Load (or simulate) one scan and score it under each parameter set.

    The scan is loaded once, and the parameter sets share one :class:`rbcdd.pipeline.Pipeline`,
    so only the stages from the first section that differs are recomputed. Never raises for a
    bad scan: a scan that cannot be loaded, has no ground truth or makes a stage fail gives a
    failed record (``error`` set).

    Returns
    -------
    list[EvalRecord] : one per parameter set, in order.
    """
    from rbcdd.pipeline import Pipeline

    t0 = time.perf_counter()
    try:
        scan = _load(task)
    except Exception as exc:  # a bad file, or a simulator failure: a failed scan, not a crash
        return [failed_record(task, error_message(exc))] * len(params_list)
    load_ms = (time.perf_counter() - t0) * 1000.0
    try:
        truth = truth_from_sidecar(scan.sidecar)
    except RbcddError as exc:
        return [failed_record(task, error_message(exc), load_ms=load_ms)] * len(params_list)
    pipeline = Pipeline(scan)
    out: list[EvalRecord] = []
    for params in params_list:
        try:
            result = pipeline.run(params)
        except Exception as exc:  # StageError names the stage; anything else is reported too
            out.append(failed_record(task, error_message(exc), truth, load_ms))
            continue
        out.append(
            record_from_result(
                result, truth, task_id=task.task_id, name=task.name, file=task.path, load_ms=load_ms
            )
        )
    return out


def _run_chunk(
    chunk: Sequence[EvalTask], params_list: Sequence[Params]
) -> list[tuple[int, list[EvalRecord]]]:
    """Worker entry point: ``(task_id, records)`` for each task of a chunk."""
    return [(t.task_id, run_task(t, params_list)) for t in chunk]


def _chunks(
    tasks: Sequence[EvalTask], n_slots: int, chunk_size: int | None
) -> list[list[EvalTask]]:
    size = chunk_size or max(1, min(8, math.ceil(len(tasks) / (max(1, n_slots) * 16))))
    return [list(tasks[i : i + size]) for i in range(0, len(tasks), size)]


def run_tasks(
    tasks: Sequence[EvalTask],
    params_list: Sequence[Params],
    *,
    workers: int = 1,
    dask_address: str | None = None,
    progress: Progress | None = None,
    chunk_size: int | None = None,
) -> list[list[EvalRecord]]:
    """Run every task under every parameter set, on the chosen executor.

    Parameters
    ----------
    tasks : the scans (task ids must be unique).
    params_list : one or more parameter sets; each scan is loaded once for all of them.
    workers : 1 runs in this process; more uses that many local processes (started with
        "spawn", so a script calling this needs the ``if __name__ == "__main__":`` guard).
    dask_address : ``tcp://HOST:PORT`` of an existing Dask scheduler; overrides ``workers``.
    progress : ``progress(done, total)`` as scans finish.
    chunk_size : tasks per job sent to a worker (default: small enough for a smooth progress
        bar, at most 8).

    Returns
    -------
    list[list[EvalRecord]] : ``[i][j]`` is task ``i`` (in task-id order) under ``params_list[j]``.

    Raises
    ------
    ParamError : ``workers`` below 1, or no parameter set.
    RbcddError : the Dask scheduler cannot be reached, dask is not installed, or a worker
        process died.
    Interrupted : Ctrl-C; it carries the records of the tasks that had finished.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParamError(f"workers must be a whole number of at least 1; got {workers!r}")
    if not params_list:
        raise ParamError("at least one parameter set is needed")
    if len({t.task_id for t in tasks}) != len(tasks):
        raise ParamError("task ids must be unique")
    params_t = tuple(params_list)
    total = len(tasks)
    results: dict[int, list[EvalRecord]] = {}

    def collect(chunk_out: list[tuple[int, list[EvalRecord]]]) -> None:
        for tid, recs in chunk_out:
            results[tid] = recs
        if progress is not None:
            progress(len(results), total)

    try:
        if dask_address is not None:
            _run_dask(tasks, params_t, dask_address, chunk_size, collect)
        elif workers == 1 or total <= 1:
            for t in tasks:
                collect([(t.task_id, run_task(t, params_t))])
        else:
            _run_processes(tasks, params_t, workers, chunk_size, collect)
    except KeyboardInterrupt:
        raise Interrupted([results[tid] for tid in sorted(results)], total) from None
    return [results[tid] for tid in sorted(results)]


def _run_processes(
    tasks: Sequence[EvalTask],
    params_t: tuple[Params, ...],
    workers: int,
    chunk_size: int | None,
    collect: Callable[[list[tuple[int, list[EvalRecord]]]], None],
) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # spawn, not fork: forking a process that runs threads (Open3D, Dask) can deadlock
    ctx = multiprocessing.get_context("spawn")
    n = min(workers, len(tasks))
    # one BLAS thread per worker: the workers already fill the cores, and OpenBLAS threads
    # spinning against each other make small matrix products tens of times slower
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARS}
    os.environ.update(dict.fromkeys(BLAS_THREAD_VARS, "1"))  # inherited by the workers
    ex = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=ignore_sigint)
    try:
        futures = [ex.submit(_run_chunk, c, params_t) for c in _chunks(tasks, n, chunk_size)]
        for fut in as_completed(futures):
            collect(fut.result())
    except BrokenProcessPool as exc:
        raise RbcddError(
            f"a worker process died ({exc}): out of memory? (a script that starts workers "
            "must guard its code with if __name__ == '__main__')"
        ) from None
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    ex.shutdown(wait=True)


def _run_dask(
    tasks: Sequence[EvalTask],
    params_t: tuple[Params, ...],
    address: str,
    chunk_size: int | None,
    collect: Callable[[list[tuple[int, list[EvalRecord]]]], None],
) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RbcddError(
            "--dask needs dask.distributed: pip install 'dask[distributed]' (or 'rbcdd[dask]')"
        ) from None
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise RbcddError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    futures: list[Any] = []
    try:
        n_slots = max(1, sum(client.nthreads().values()))
        chunks = _chunks(tasks, n_slots, chunk_size)
        futures = client.map(_run_chunk, chunks, params_list=params_t, pure=False)
        for fut in as_completed(futures, loop=client.loop):
            try:
                out = fut.result()
            except Exception as exc:
                one_line = " ".join(str(exc).split())
                raise RbcddError(
                    f"a Dask worker failed: {type(exc).__name__}: {one_line} "
                    "(are rbcdd and its dependencies installed on the workers?)"
                ) from None
            collect(out)
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
