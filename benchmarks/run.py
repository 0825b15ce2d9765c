"""Pipeline speed on 640 x 480 scans: median wall time per stage and in total.

Run with ``make bench`` (or ``python -m benchmarks.run [--repeat N] [--stride S]``). Each
repetition runs a fresh :class:`~rbcdd.pipeline.Pipeline`, so no stage is served from the
cache. The scans are the four real Kinect captures shipped in ``assets/real`` and two
simulated ones (a closed door at 2.5 m, frontal and at 45°).

The stages' compiled kernels (numba) are compiled on their first call after an install, about
twenty seconds on the 2-core machine, and loaded from numba's on-disk cache after that. One
warm-up run, timed and reported but not counted, comes first, and one more per scan.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from rbcdd.io import load_scan, make_scan
from rbcdd.io.organize import organize
from rbcdd.params import Params
from rbcdd.pipeline import STAGES, Pipeline
from rbcdd.scan import Scan

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def scans() -> list[tuple[str, Scan]]:
    """The benchmark's scans, all 640 x 480."""
    out = [(p.stem, load_scan(p)) for p in sorted((ASSETS / "real").glob("*.pcd"))]
    from rbcdd import synth

    for angle in (90.0, 45.0):
        pos = [p for p in synth.protocol_positions() if abs(p.distance_m - 2.5) < 0.06]
        pick = min(pos, key=lambda p: abs(p.angle_deg - angle))
        sample = synth.make_sample("closed", pick, 0, 0.0, "kinect", None)
        pts, side = synth.simulate(sample)
        out.append(
            (
                f"sim_closed_{angle:.0f}deg",
                make_scan(pts, heading_deg=side["heading_deg"], heading_source="sidecar"),
            )
        )
    return out


def measure(scan: Scan, params: Params, repeat: int) -> dict[str, float]:
    """Median milliseconds per stage and in total over ``repeat`` uncached runs."""
    runs: dict[str, list[float]] = {s: [] for s in (*STAGES, "total")}
    Pipeline(scan).run(params)  # warm caches of numpy, scipy and open3d, not counted
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = Pipeline(scan).run(params)
        wall = (time.perf_counter() - t0) * 1000.0
        for s in STAGES:
            runs[s].append(res.timings_ms[s])
        runs["total"].append(wall)
    return {k: statistics.median(v) for k, v in runs.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15, help="runs per scan (default 15)")
    parser.add_argument("--stride", type=int, default=None, help="override normals.grid_stride")
    args = parser.parse_args(argv)
    params = Params()
    if args.stride is not None:
        params = params.replace("normals.grid_stride", args.stride)
    rows = []
    all_scans = scans()
    t0 = time.perf_counter()
    Pipeline(all_scans[0][1]).run(params)  # compiles or loads the kernels
    warm_s = time.perf_counter() - t0
    for name, scan in all_scans:
        assert scan.points.shape == (480, 640, 3)
        rows.append((name, measure(scan, params, args.repeat)))
    head = "| scan | " + " | ".join(STAGES) + " | total |"
    print(
        f"warm-up run, not counted (compiles the kernels after an install, else loads them): "
        f"{warm_s:.2f} s"
    )
    print(f"median ms over {args.repeat} runs, grid stride {params.normals.grid_stride}")
    print(head)
    print("|" + "---|" * (len(STAGES) + 2))
    for name, m in rows:
        print(
            f"| {name} | "
            + " | ".join(f"{m[s]:.1f}" for s in STAGES)
            + f" | **{m['total']:.1f}** |"
        )
    totals = np.array([m["total"] for _, m in rows])
    print(
        "| median of scans | "
        + " | ".join(f"{statistics.median(m[s] for _, m in rows):.1f}" for s in STAGES)
        + f" | **{np.median(totals):.1f}** |"
    )
    grid_ms = [organize_ms(scan, args.repeat) for _, scan in all_scans]
    print(
        "putting each scan's points back on its grid from an unorganized copy (loading, "
        f"rbcdd.io.organize): median {statistics.median(grid_ms):.1f} ms, "
        f"at most {max(grid_ms):.1f} ms"
    )
    return 0


def organize_ms(scan: Scan, repeat: int) -> float:
    """Median milliseconds :func:`rbcdd.io.organize.organize` takes over the scan's valid points
    in an unorganized copy (NaNs dropped, as a PLY export has them)."""
    flat = scan.points.reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        found = organize(flat)
        times.append((time.perf_counter() - t0) * 1000.0)
        assert not isinstance(found, str), found
    return statistics.median(times)


if __name__ == "__main__":
    raise SystemExit(main())
