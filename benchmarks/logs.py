"""Speed and memory on robot logs: decoding and detection per frame, workers, the fusion of
door tracks, and streaming a 3 GB bag.

Run with ``make bench`` (or ``python -m benchmarks.logs [--frames N] [--big-gb G]``). It
records a simulated drive (``rbcdd.synth.record``) as a ROS1 bag of organized 640 x 480
``sensor_msgs/PointCloud2`` frames in a temporary folder, then measures:

- **per frame, on one core** (a child process pinned to one CPU, one BLAS thread): the time to
  read and decode a frame from the bag (``rbcdd.io.bag``), to run the detector on it, and both;
  medians over the frames;
- **frames per second** of ``rbcdd detect BAG`` (:func:`rbcdd.stream.detect_frames`) with one
  and with two workers, decoding included (done by the workers, as the command does);
- **the fusion** of ``rbcdd doors`` (:mod:`rbcdd.doormap`): per frame, building its view and
  moving its doors into the fixed frame and associating them, and the end's count of the
  frames in view, divided over the frames; the median of ``FUSION_PASSES`` passes, with their
  range;
- **peak memory** of ``rbcdd detect --json`` streaming a bag of ``--big-gb`` GB (the drive's
  frames repeated to that size), as the largest resident set of the process;
- **the debugger** (skipped with ``--no-browser``): the bag opened in ``rbcdd app`` in headless
  chromium, the Timeline tab's frame slider stepped with the arrow keys, each step timed from
  the key's event to the first animation frame after the headline names the new frame (as
  ``benchmarks.app_latency`` times a control change): a step to a frame not shown before
  ("uncached": read, decoded and run through every stage), then back and forth to frames just
  shown ("cached": their stages kept), ``--steps`` times.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def record_drive(folder: Path, frames: int) -> Path:
    """A drive past closed doors, ``frames`` PointCloud2 frames at 15 Hz, as a ROS1 bag."""
    from rbcdd.synth.drive import random_drive
    from rbcdd.synth.record import write_drive

    drive = random_drive(7, 6, states=("closed", "open", "closed", "niche", "closed", "wall"))
    return write_drive(folder / "drive", drive, fmt="ros1", depth="points", frames=frames)


def big_bag(source: Path, out: Path, gigabytes: float) -> tuple[Path, int]:
    """A ROS1 bag of ``gigabytes`` GB: the PointCloud2 messages of ``source`` over and over,
    a fresh stamp each time; returns it and its number of frames."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([source], default_typestore=ts) as reader:
        conn = next(c for c in reader.connections if c.msgtype == "sensor_msgs/msg/PointCloud2")
        raws = [raw for _, _, raw in reader.messages(connections=[conn])]
    target = int(gigabytes * 1e9)
    n, size = 0, 0
    with Writer(out) as w:
        c = w.add_connection(conn.topic, conn.msgtype, typestore=ts)
        stamp = 1_700_000_000 * 10**9
        while size < target:
            raw = raws[n % len(raws)]
            w.write(c, stamp + n * 66_666_666, raw)
            n, size = n + 1, size + len(raw)
    return out, n


def one_core(bag: Path) -> dict[str, float]:
    """Per-frame medians (ms) of decoding, detection and both, in this process on one core."""
    from rbcdd.io.logs import FrameQuery, open_log
    from rbcdd.parallel import reuse_freed_memory
    from rbcdd.params import Params
    from rbcdd.stream import frame_report

    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    reuse_freed_memory()  # as `rbcdd detect` does
    params = Params()
    log = open_log(bag)
    decode, detect = [], []
    frames = log.frames(FrameQuery())
    first = True
    while True:
        t0 = time.perf_counter()
        frame = next(frames, None)
        t1 = time.perf_counter()
        if frame is None:
            break
        report, error = frame_report(frame, params, str(bag))
        t2 = time.perf_counter()
        assert report is not None, error
        if first:  # loads the compiled kernels: not counted
            first = False
            continue
        decode.append((t1 - t0) * 1e3)
        detect.append((t2 - t1) * 1e3)
    both = [a + b for a, b in zip(decode, detect, strict=True)]
    return {
        "decode": statistics.median(decode),
        "detect": statistics.median(detect),
        "both": statistics.median(both),
        "frames": float(len(both)),
    }


RATE_SKIP = 10
"""Frames whose results are not counted in :func:`rate`: the workers' start-up (spawning,
importing, loading the compiled kernels) is paid once per log, not per frame."""


def rate(bag: Path, workers: int) -> float:
    """Frames per second of the detector over the bag, decoding included, in the steady
    state: from the ``RATE_SKIP``-th result to the last."""
    from rbcdd.io.logs import FrameQuery, open_log
    from rbcdd.params import Params
    from rbcdd.stream import detect_frames

    log = open_log(bag)
    stamps = [
        time.perf_counter()
        for _ in detect_frames(log.frames(FrameQuery(), decode=False), Params(), str(bag), workers)
    ]
    assert len(stamps) > RATE_SKIP + 1, "too few frames to time"
    return (len(stamps) - 1 - RATE_SKIP) / (stamps[-1] - stamps[RATE_SKIP])


FUSION_PASSES = 15
"""Times the fusion is run over the frames' reports: one pass of 120 frames takes 60-120 ms, short
enough for a busy moment of the host to move its mean by a tenth."""


def fusion(bag: Path, passes: int = FUSION_PASSES) -> tuple[list[float], int]:
    """The fusion's milliseconds per frame in each of ``passes`` runs over the frames' reports
    (each from a fresh :class:`~rbcdd.doormap.DoorMap`), and the tracks it made."""
    import numpy as np

    from rbcdd.doorlog import fixed_frame, posed_frames
    from rbcdd.doormap import DoorMap, detections, frame_view
    from rbcdd.io.logs import FrameQuery, open_log
    from rbcdd.params import Params
    from rbcdd.stream import frame_report

    log = open_log(bag)
    fixed = fixed_frame(log, None)
    frames = []
    for posed in posed_frames(log, FrameQuery(), fixed, "odom"):
        report, _ = frame_report(posed.frame, Params(), str(bag))
        frames.append((posed, report))
    per_frame: list[float] = []
    tracks = 0
    for _ in range(passes):
        door_map = DoorMap(fixed)
        t0 = time.perf_counter()
        for posed, report in frames:
            scan = posed.frame.scan
            assert scan is not None and posed.T_fixed_body is not None and report is not None
            view = frame_view(
                posed.frame.index, posed.frame.stamp_ns, posed.T_fixed_body, scan.points
            )
            door_map.add(view, detections(report, np.asarray(posed.T_fixed_source)))
        door_map.finish()
        per_frame.append((time.perf_counter() - t0) * 1e3 / len(frames))
        tracks = len(door_map.tracks)
    return per_frame, tracks


def peak_memory_mb(bag: Path) -> tuple[float, float]:
    """Largest resident set (MB) of ``rbcdd detect --json BAG`` streaming the whole bag, and
    its wall time (s)."""
    # this process's RUSAGE_CHILDREN also holds the worker pools it ran before: a wrapper
    # process whose only child is the detector reports that child's peak alone
    wrapper = (
        "import resource, subprocess, sys; "
        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "rbcdd.cli", "detect", "--json", str(bag)]
    out = subprocess.run(
        [sys.executable, "-c", wrapper, *cmd], check=True, capture_output=True, text=True, cwd=ROOT
    )
    wall = time.perf_counter() - t0
    return int(out.stdout.split()[-1]) / 1024.0, wall


def app_steps(bag: Path, steps: int) -> tuple[list[float], list[float]]:
    """Milliseconds from an arrow key on the frame slider to the frame on screen, to frames
    not shown before and to frames just shown."""
    from playwright.sync_api import sync_playwright

    from app.main import serve
    from benchmarks.app_latency import (
        _INSTRUMENT,
        _RESET,
        _collect,
        _settle,
        _slider,
    )
    from benchmarks.browser import CHROMIUM, CHROMIUM_ARGS

    handle = serve(str(bag), port=0, block=False)
    fresh: list[float] = []
    cached: list[float] = []
    try:
        tl = handle.app.timeline
        deadline = time.monotonic() + 300
        while not tl.strip_complete() and time.monotonic() < deadline:  # the pass is done
            time.sleep(0.5)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.set_default_timeout(60_000)
            page.goto(handle.url)
            page.locator("h3", has_text="Verdict:").first.wait_for()
            handle.app.wait_idle(60)
            page.get_by_role("tab", name="Timeline").click()
            _settle(page)
            page.evaluate(_INSTRUMENT)
            thumb, _ = _slider(page, "frame")
            # k -> k+1 (not shown before), back to k and on to k+1 again (both just shown)
            for k in range(steps):
                for key, out, i in (
                    ("ArrowRight", fresh, k + 1),
                    ("ArrowLeft", cached, k),
                    ("ArrowRight", cached, k + 1),
                ):
                    thumb.focus()
                    page.evaluate(_RESET)
                    thumb.press(key)
                    out.append(_collect(page, handle, f"{bag.name} #{i} ", "edit").screen_ms)
                    page.wait_for_timeout(300)
            browser.close()
    finally:
        handle.stop()
    return fresh, cached


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="frames of the drive (120)")
    parser.add_argument("--big-gb", type=float, default=3.0, help="size of the big bag (3)")
    parser.add_argument("--steps", type=int, default=10, help="slider steps in the app (10)")
    parser.add_argument("--no-browser", action="store_true", help="skip the debugger's part")
    parser.add_argument("--one-core", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one_core:  # the child: per-frame times on one core
        r = one_core(Path(args.one_core))
        print(" ".join(f"{k}={v}" for k, v in r.items()))
        return 0
    with tempfile.TemporaryDirectory(prefix="rbcdd-bench-") as tmp:
        t0 = time.perf_counter()
        bag = record_drive(Path(tmp), args.frames)
        size_mb = bag.stat().st_size / 1e6
        print(
            f"recorded {args.frames} frames ({size_mb:.0f} MB) in {time.perf_counter() - t0:.0f} s"
        )
        env = {**os.environ, **dict.fromkeys(("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"), "1")}
        child = subprocess.run(
            [sys.executable, "-m", "benchmarks.logs", "--one-core", str(bag)],
            check=True,
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=env,
        )
        per = {k: float(v) for k, v in (kv.split("=") for kv in child.stdout.split())}
        one, two = rate(bag, 1), rate(bag, 2)
        fuse, tracks = fusion(bag)
        fresh, cached = ([], []) if args.no_browser else app_steps(bag, args.steps)
        big, n_big = big_bag(bag, Path(tmp) / "big.bag", args.big_gb)
        peak, wall = peak_memory_mb(big)
        big_gb = big.stat().st_size / 1e9
    print(f"\nRobot logs: a ROS1 bag of 640 x 480 PointCloud2 frames ({args.frames} frames)\n")
    print("| measure | median | target |")
    print("|---|---|---|")
    print(f"| read + decode a frame, one core | {per['decode']:.1f} ms | |")
    print(f"| detection of a frame, one core | {per['detect']:.1f} ms | |")
    print(f"| decode + detection, one core | **{per['both']:.1f} ms** | ≤ 33 ms |")
    print(f"| `rbcdd detect BAG`, 1 worker | {one:.1f} frames/s | |")
    print(f"| `rbcdd detect BAG --workers 2` | {two:.1f} frames/s ({two / one:.2f}×) | ≥ 1.7× |")
    plural = "" if tracks == 1 else "s"
    print(
        f"| door-track fusion per frame ({tracks} track{plural}; median of {len(fuse)} passes, "
        f"{min(fuse):.2f}-{max(fuse):.2f}) | {statistics.median(fuse):.2f} ms | < 1 ms |"
    )
    print(
        f"| peak memory streaming a {big_gb:.2f} GB bag ({n_big} frames, {wall:.0f} s) "
        f"| {peak:.0f} MB | < 1024 MB |"
    )
    if fresh:
        print(
            f"| debugger: a frame not shown before, on screen after an arrow key "
            f"({len(fresh)} steps) | {statistics.median(fresh):.0f} ms | < 400 ms |"
        )
        print(
            f"| debugger: a frame just shown, on screen after an arrow key "
            f"({len(cached)} steps) | {statistics.median(cached):.0f} ms | < 150 ms |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
