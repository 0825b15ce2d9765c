"""``rbcdd detect SCAN|LOG [...]``: decide whether each scan, or each frame of a robot log,
shows a closed door.

One verdict per scan or frame: readable text, or with ``--json`` one JSON object per line (the
keys are listed in ``docs/conventions.md``; a log's frames add ``frame``, ``stamp_ns`` and
``topic``). An input or a frame that fails prints one line naming it on stderr; the others are
still processed, and the exit status is then 2. A log damaged part-way gives the frames before
the damage, then its error line.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rbcdd.cli.logs import add_log_options, run_log
from rbcdd.cli.options import check_positive, finite_float, params_from
from rbcdd.errors import RbcddError, ScanError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    d = sub.add_parser("detect", help="decide whether each scan shows a closed door")
    d.add_argument(
        "paths",
        nargs="+",
        help="scan files (.pcd .ply .xyz .npz) or folders of them; robot logs (ROS bags, "
        "depth-image folders or PNGs)",
    )
    d.add_argument(
        "--heading",
        type=finite_float,
        default=None,
        help="robot heading in degrees (CCW about +z)",
    )
    d.add_argument(
        "--frame", choices=("body", "optical"), default=None, help="frame the files are stored in"
    )
    d.add_argument("--params", default=None, help="parameter file (TOML)")
    d.add_argument("--json", action="store_true", help="one JSON object per input per line")
    add_log_options(d)
    d.add_argument(
        "--workers", type=int, default=1, metavar="N", help="processes for a log's frames"
    )
    d.set_defaults(func=run)


def expand_paths(paths: Sequence[str]) -> list[Path]:
    """Files as given, and the scan files inside any folder given (sorted); a folder that is a
    robot log (a ROS2 bag, depth images) stays as it is."""
    from rbcdd.io import SCAN_SUFFIXES
    from rbcdd.io.logs import is_log

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not is_log(p):
            found = sorted(
                q for q in p.iterdir() if q.suffix.lower() in SCAN_SUFFIXES and q.is_file()
            )
            out.extend(found or [p])  # an empty folder stays, to be reported as such
        else:
            out.append(p)
    return out


def human(report: dict[str, Any]) -> str:
    """The readable form of one ``--json`` object."""
    lines = [f"{report['file']}: {'CLOSED DOOR' if report['closed_door'] else 'no closed door'}"]
    for d in report["doors"]:
        c = ", ".join(f"{v:+.2f}" for v in d["center_sensor"])
        cl = [s for s, v in d["clipped"].items() if v]
        lines.append(
            f"  door at ({c}) m, {d['width_m']:.2f} m x {d['height_m']:.2f} m"
            + (f", clipped {'/'.join(cl)}" if cl else "")
        )
    lines.append(f"  {report['reason']}")
    lines += [f"  note: {n}" for n in report.get("notes", [])]
    lines.append(
        f"  heading {report['heading_deg']:.1f}° ({report['heading_source']}), "
        f"{report['n_planes']} planes, {report['timings_ms']['total']:.0f} ms"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rbcdd.io import SCAN_SUFFIXES, load_scan
    from rbcdd.io.logs import is_log
    from rbcdd.pipeline import detect, to_json

    params = params_from(args)
    check_positive("--workers", args.workers)
    failed = False
    for path in expand_paths(args.paths):
        if is_log(path):
            failed = not run_log(path, args, params) or failed
            continue
        try:
            if path.is_dir():
                raise ScanError(f"no scan files ({' '.join(SCAN_SUFFIXES)}) in this folder")
            scan = load_scan(path, frame=args.frame, heading_deg=args.heading)
            report = to_json(detect(scan, params), str(path))
        except RbcddError as exc:
            print(f"rbcdd: {path}: {exc}", file=sys.stderr)
            failed = True
            continue
        except Exception as exc:  # a bug must not cost the other files their verdicts
            print(f"rbcdd: {path}: internal error ({type(exc).__name__}: {exc})", file=sys.stderr)
            failed = True
            continue
        print(json.dumps(report) if args.json else human(report), flush=True)
    return 2 if failed else 0
