"""``rbcdd generate protocol OUT``: simulate the paper's protocol and write it as scan files
with ground-truth sidecars (or, with ``--dry-run``, only print its Table 1);
``rbcdd generate drive OUT``: record a simulated robot drive as a ROS bag, its truth beside it."""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from rbcdd.cli.options import add_protocol_options, protocol_samples
from rbcdd.cli.progress import ProgressBar
from rbcdd.errors import RbcddError
from rbcdd.regions import FAR_BANDS, distance_band_of


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    g = sub.add_parser("generate", help="write a simulated dataset")
    gsub = g.add_subparsers(dest="dataset", required=True)
    gp = gsub.add_parser(
        "protocol",
        help="the paper's protocol: every grid position around the door, for each state",
    )
    gp.add_argument("out", metavar="OUT", help="output folder (created if missing)")
    gp.add_argument(
        "--dry-run",
        action="store_true",
        help="print the dataset's Table 1 without simulating or writing anything",
    )
    add_protocol_options(gp)
    gp.add_argument(
        "--format",
        choices=("pcd", "npz"),
        default="pcd",
        help="scan file format (both keep the 640x480 organization; default pcd)",
    )
    gp.set_defaults(func=run_protocol)
    gd = gsub.add_parser(
        "drive",
        help="a robot driving past doors, recorded as a ROS bag (truth in a sidecar)",
    )
    gd.add_argument("out", metavar="OUT", help="the bag (ROS1: OUT.bag; ROS2: the folder OUT)")
    gd.add_argument("--format", choices=("ros1", "ros2", "mcap"), default="ros1")
    depth = gd.add_mutually_exclusive_group()
    depth.add_argument(
        "--depth-image",
        action="store_true",
        help="record a 16UC1 depth Image and its CameraInfo (default: PointCloud2)",
    )
    depth.add_argument(
        "--compressed-depth",
        action="store_true",
        help="record the compressedDepth transport (PNG) and its CameraInfo",
    )
    gd.add_argument("--frames", type=int, default=None, metavar="N", help="at most N frames")
    gd.add_argument("--seed", type=int, default=0, help="the drive's seed (default 0)")
    gd.add_argument("--modules", type=int, default=6, metavar="N", help="wall modules (default 6)")
    gd.add_argument("--rate", type=float, default=15.0, metavar="HZ", help="camera rate (15)")
    gd.add_argument(
        "--odom-drift",
        type=float,
        default=0.0,
        metavar="DEG",
        help="the odometry's yaw error at the end of the drive (default 0)",
    )
    gd.set_defaults(func=run_drive)


def run_drive(args: argparse.Namespace) -> int:
    """Record a simulated drive."""
    from rbcdd.synth.drive import random_drive
    from rbcdd.synth.record import write_drive

    if args.frames is not None and args.frames < 1:
        raise RbcddError(f"--frames must be at least 1; got {args.frames}")
    drive = random_drive(
        args.seed, args.modules, camera_rate_hz=args.rate, odom_drift_deg=args.odom_drift
    )
    depth = "image" if args.depth_image else "compressed" if args.compressed_depth else "points"
    total = len(drive.camera_times_s()) if args.frames is None else args.frames
    path = write_drive(
        Path(args.out),
        drive,
        fmt=args.format,
        depth=depth,
        frames=args.frames,
        progress=ProgressBar("generate", unit="frames"),
    )
    states = ", ".join(m.state for m in drive.modules)
    print(f"Wrote {path} ({min(total, len(drive.camera_times_s()))} frames; modules: {states})")
    return 0


def run_protocol(args: argparse.Namespace) -> int:
    """Simulate and write the protocol, print Table 1."""
    from rbcdd.synth import format_table1, table1, write_protocol

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RbcddError(f"{out}: exists and is not a folder")
    samples, _ = protocol_samples(args)
    by_state = Counter(s.label for s in samples)
    states = ", ".join(f"{n} {state}" for state, n in by_state.items())
    if args.dry_run:
        print(f"Would write {len(samples)} scans to {out} ({states}), seed {args.seed}")
    else:
        try:
            write_protocol(out, samples, fmt=args.format, progress=ProgressBar("generate"))
        except OSError as exc:
            raise RbcddError(f"{out}: cannot write: {exc.strerror or exc}") from None
        print(f"Wrote {len(samples)} scans to {out} ({states}), seed {args.seed}")
    print()
    print("Closed-door samples by angle region and distance band (Table 1)")
    print(format_table1(table1(samples)), flush=True)
    bands = (distance_band_of(s.distance_m) for s in samples if s.label == "closed")
    far = Counter(b for b in bands if b in FAR_BANDS)
    if far:
        counts = ", ".join(f"{far.get(b, 0)} at {b} m" for b in FAR_BANDS)
        print(f"Beyond the table: {sum(far.values())} closed-door samples ({counts})", flush=True)
    return 0
