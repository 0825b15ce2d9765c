"""Tests of rbcdd.parallel: the spawned workers the detector and the evaluation run on."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from rbcdd.parallel import BLAS_THREAD_VARS, SharedArray, SharedSlots, ordered_map, process_pool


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


def test_ordered_map_gives_results_in_order_drawing_jobs_only_as_results_come_back() -> None:
    given: list[int] = []
    drawn: list[tuple[int, int]] = []  # (job, results given back when it was drawn)

    def jobs() -> Iterator[tuple[int, tuple[int, int]]]:
        for i in range(12):
            drawn.append((i, len(given)))
            yield i, (i, 2)

    for key, result in ordered_map(pow, jobs(), workers=2, in_flight=3):
        assert result == key**2
        given.append(key)
    assert given == list(range(12))
    # a job is drawn once at most 3 of those before it are unanswered: job i after i - 3
    assert all(answered >= i - 3 for i, answered in drawn)
    assert any(answered == i - 3 for i, answered in drawn[3:])


def test_ordered_map_gives_back_the_jobs_in_flight_before_the_sources_error() -> None:
    def jobs() -> Iterator[tuple[int, tuple[int, int]]]:
        for i in range(5):
            yield i, (i, 3)
        raise OSError("the log breaks off")

    given: list[int] = []
    with pytest.raises(OSError, match="breaks off"):
        for key, result in ordered_map(pow, jobs(), workers=2, in_flight=3):
            assert result == key**3
            given.append(key)
    assert given == [0, 1, 2, 3, 4]


def test_shared_slots_carry_arrays_to_the_workers_and_reuse_their_blocks() -> None:
    import numpy as np

    arrays = [np.arange(n, dtype=np.float32).reshape(-1, 2) * k for k, n in enumerate((8, 8, 40))]
    slots = SharedSlots(2)
    try:
        shared = [slots.put(a) for a in arrays[:2]]
        jobs = ((i, (s,)) for i, s in enumerate(shared))
        got = dict(ordered_map(SharedArray.array, jobs, workers=2, in_flight=1))
        for i, a in enumerate(arrays[:2]):
            np.testing.assert_array_equal(got[i], a)
        # the third array goes into the first slot again, grown to fit it
        third = slots.put(arrays[2])
        assert third.name != shared[0].name and third.shape == (20, 2)
        np.testing.assert_array_equal(third.array(), arrays[2])
        assert slots.put(arrays[0]).name == shared[1].name  # it fits: the same block
    finally:
        slots.close()


_FAULTS = """
import resource, sys
import numpy as np
from rbcdd.parallel import reuse_freed_memory
if sys.argv[1] == "reuse":
    assert reuse_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for i in range(30):
    raw = bytes(4_915_310 + i)  # a message as read, 5 MB, its size varying
    pts = np.ones((480, 640, 3), dtype=np.float32)  # its points
    big = np.zeros(40 << 20, dtype=np.uint8) if i % 10 == 0 else None  # now and then more
    out = pts * 2
    del raw, big, pts, out
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def test_reusing_freed_memory_spares_a_frames_arrays_their_page_faults() -> None:
    import subprocess
    import sys

    def faults(mode: str) -> int:
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS, mode], check=True, capture_output=True, text=True
        )
        return int(out.stdout)

    fresh, kept = faults("fresh"), faults("reuse")
    # memory handed back faults in again, a fault per page, frame after frame; memory kept
    # is faulted in about once
    assert fresh > 30 * 1000
    assert kept < fresh / 5
