"""The detector beyond the protocol: the same scenes through other sensors, formats and places.

Run with ``python -m benchmarks.generalize [--closed N] [--negatives N] [--far N] [--workers N]
[--params FILE.toml] [--variants NAME,NAME]``. The
scans are those of the protocol with another seed (7, not the evaluation's 0), a spread subset
of the closed doors and of the four negative states, each rendered again with one thing changed
that the protocol holds fixed:

- ``protocol``: as the protocol draws them (the reference row);
- ``unorganized``: saved as a cloud with the no-returns dropped (a PLY export);
- ``zeros``: no-returns written as (0, 0, 0) instead of NaN;
- ``no heading``: no heading given, so it is estimated from the scan;
- ``exact depth``: no noise, quantization or dropouts;
- ``gaussian 1 cm``: constant 1 cm noise instead of the Kinect model;
- ``fx 580``: a camera of 580 px focal length (a narrower view);
- ``848x480 fx 600`` and ``1280x720 fx 920``: other cameras' images;
- ``recess 3-5 cm``: shallow frames (the protocol draws 5-20 cm);
- ``3.5-5 m``: robot positions beyond the protocol's half ring, at 30-150 degrees (the
  ``--far`` closed doors and as many negatives, seed 11), with and without a heading.

It prints one row per variant: doors found of those shown, and false alarms. Nothing here is
tuned on: the variants are for seeing where the detector stands on scans it was not built on.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from rbcdd import synth
from rbcdd.eval import protocol_subset, spread_subset
from rbcdd.io import make_scan
from rbcdd.params import Params, load_params
from rbcdd.pipeline import detect
from rbcdd.synth import Sample

STATES = ("closed", "open", "half_open", "wall", "niche")


def _noise(**kw: Any) -> Callable[[Sample], Sample]:
    return lambda s: dataclasses.replace(s, noise=dataclasses.replace(s.noise, **kw))


def _camera(**kw: Any) -> Callable[[Sample], Sample]:
    return lambda s: dataclasses.replace(s, camera=dataclasses.replace(s.camera, **kw))


def _shallow(s: Sample) -> Sample:
    if s.scene.state not in synth.DOOR_STATES:
        return s
    sc = s.scene
    recess = 0.03 + 0.02 * ((s.index * 0.618034) % 1.0)  # spread over 3-5 cm
    thick = max(sc.wall_thickness_m - sc.recess_m + recess, recess + sc.leaf_thickness_m + 0.01)
    return dataclasses.replace(
        s, scene=dataclasses.replace(sc, recess_m=recess, wall_thickness_m=thick)
    )


def _same(s: Sample) -> Sample:
    return s


# name -> (how the sample changes, how its points change, whether the heading is given)
VARIANTS: dict[str, tuple[Callable[[Sample], Sample], str, bool]] = {
    "protocol": (_same, "", True),
    "unorganized": (_same, "unorganized", True),
    "zeros": (_same, "zeros", True),
    "no heading": (_same, "", False),
    "exact depth": (_noise(kind="none"), "", True),
    "gaussian 1 cm": (_noise(kind="gaussian", sigma_m=0.01), "", True),
    "fx 580": (_camera(fx=580.0, fy=580.0), "", True),
    "848x480 fx 600": (_camera(width=848, height=480, fx=600.0, fy=600.0, cx=423.5), "", True),
    "1280x720 fx 920": (
        _camera(width=1280, height=720, fx=920.0, fy=920.0, cx=639.5, cy=359.5),
        "",
        True,
    ),
    "recess 3-5 cm": (_shallow, "", True),
}


# the far positions' rows: whether the heading is given
FAR = {"3.5-5 m": True, "3.5-5 m, no heading": False}


def _points(pts: np.ndarray, how: str) -> np.ndarray:
    if how == "unorganized":
        flat = pts.reshape(-1, 3)
        return flat[np.isfinite(flat).all(axis=1)]
    if how == "zeros":
        return np.nan_to_num(pts, nan=0.0)
    return pts


def run_one(job: tuple[str, Sample, Params]) -> tuple[str, bool, bool]:
    """(variant, has a closed door, detected one) of one sample under one variant."""
    name, sample, params = job
    change, how, with_heading = VARIANTS[name] if name in VARIANTS else (_same, "", FAR[name])
    s = change(sample)
    pts, side = synth.simulate(s)
    scan = make_scan(
        _points(pts, how),
        heading_deg=side["heading_deg"] if with_heading else None,
        heading_source="sidecar" if with_heading else None,
    )
    return name, s.scene.state == "closed", bool(detect(scan, params).decision.closed_door)


def _far_samples(n: int) -> list[Sample]:
    pos = synth.protocol_positions(0.1, 3.5, 5.0, 30.0)
    idx = spread_subset(len(pos), n)
    out = [synth.make_sample("closed", pos[i], 11) for i in idx]
    return out + [synth.make_sample(STATES[1 + k % 4], pos[i], 11) for k, i in enumerate(idx)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--closed", type=int, default=80, help="closed doors (default 80)")
    parser.add_argument("--negatives", type=int, default=40, help="negatives (default 40)")
    parser.add_argument("--far", type=int, default=60, help="far closed doors (default 60)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--params", default=None, help="parameter file (TOML)")
    parser.add_argument(
        "--variants", default=None, help="comma-separated variant names (default: all)"
    )
    args = parser.parse_args(argv)
    params = load_params(args.params) if args.params else Params()
    names = [*VARIANTS, *FAR]
    if args.variants:
        names = [n.strip() for n in args.variants.split(",")]
        unknown = [n for n in names if n not in VARIANTS and n not in FAR]
        if unknown:
            parser.error(f"unknown variants {unknown}; choose from {[*VARIANTS, *FAR]}")
    samples = protocol_subset(STATES, 7, per_negative=352)
    closed = [s for s in samples if s.scene.state == "closed"]
    negative = [s for s in samples if s.scene.state != "closed"]
    picked = [closed[i] for i in spread_subset(len(closed), args.closed)] + [
        negative[i] for i in spread_subset(len(negative), args.negatives)
    ]
    jobs = [(name, s, params) for name in VARIANTS if name in names for s in picked]
    if any(name in FAR for name in names):
        far = _far_samples(args.far)
        jobs += [(name, s, params) for name in FAR if name in names for s in far]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run_one, jobs, chunksize=4))
    print(f"{len(jobs)} scans in {time.perf_counter() - t0:.0f} s (seed 7; far positions seed 11)")
    print("| variant | doors found | false alarms |")
    print("|---|---|---|")
    for name in names:
        rows = [r for r in results if r[0] == name]
        pos = [r for r in rows if r[1]]
        neg = [r for r in rows if not r[1]]
        found = sum(r[2] for r in pos)
        alarms = sum(r[2] for r in neg)
        print(f"| {name} | {found}/{len(pos)} | {alarms}/{len(neg)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
