"""``rbcdd generate protocol OUT``: simulate the paper's protocol and write it as scan files
with ground-truth sidecars (or, with ``--dry-run``, only print its Table 1)."""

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
