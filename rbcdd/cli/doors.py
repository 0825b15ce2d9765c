"""``rbcdd doors LOG``: the doors a robot log passed, fused over its frames into door tracks in a
fixed frame (``map`` when the log's transforms have it, else ``odom``).

A readable table, or with ``--json`` one object ``{"frame_id": ..., "doors": [...]}`` (the keys
are listed in ``docs/conventions.md``). A frame that fails prints its error line on stderr and
the others go on; a log damaged part-way gives the tracks of the frames before the damage, then
its error line. Either way the exit status is then 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from rbcdd.cli.logs import add_log_options, query_from
from rbcdd.cli.options import check_positive
from rbcdd.cli.progress import ProgressBar


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    d = sub.add_parser(
        "doors", help="fuse a robot log's detections into door tracks in a fixed frame"
    )
    d.add_argument("log", metavar="LOG", help="a ROS bag (ROS1 .bag, ROS2 folder or .mcap)")
    d.add_argument(
        "--frame-id",
        default=None,
        metavar="FRAME",
        help="the fixed frame of the tracks (default: map when the log has it, else odom)",
    )
    d.add_argument(
        "--no-carry-heading",
        dest="carry_heading",
        action="store_false",
        help="estimate each frame's heading from its scan instead of carrying it by odometry",
    )
    d.add_argument(
        "--frame", choices=("body", "optical"), default=None, help="frame the points are in"
    )
    d.add_argument(
        "--params", default=None, help="parameter file (TOML; a [tracks] table sets tracking)"
    )
    d.add_argument("--json", action="store_true", help="one JSON object")
    d.add_argument("--workers", type=int, default=1, metavar="N", help="processes for the frames")
    add_log_options(d)
    d.set_defaults(func=run)


def table(doc: dict[str, Any], first_stamp_ns: int | None) -> str:
    """The readable form of the ``--json`` object: one line per track."""
    doors = doc["doors"]
    lines = [f"{len(doors)} door track{'s' * (len(doors) != 1)} in {doc['frame_id']}"]
    if not doors:
        return lines[0]
    lines.append(
        f"{'id':>3}  {'state':<10}  {'x':>7} {'y':>7} {'z':>5}  {'width':>12}  {'height':>12}"
        f"  {'shut/in view':>12}  {'seen (s)':>13}  best frame"
    )
    t0 = first_stamp_ns if first_stamp_ns is not None else min(d["first_stamp_ns"] for d in doors)
    for d in doors:
        x, y, z = d["position_m"]
        seen = f"{(d['first_stamp_ns'] - t0) / 1e9:.1f}-{(d['last_stamp_ns'] - t0) / 1e9:.1f}"
        lines.append(
            f"{d['id']:>3}  {d['state']:<10}  {x:>7.2f} {y:>7.2f} {z:>5.2f}"
            f"  {d['width_m']:>5.2f} ±{d['width_spread_m']:<5.2f}"
            f"  {d['height_m']:>5.2f} ±{d['height_spread_m']:<5.2f}"
            f"  {d['frames_closed']:>5}/{d['frames_in_view']:<6}  {seen:>13}  {d['best_frame']}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rbcdd.doorlog import run_doors
    from rbcdd.io.logs import FrameQuery, open_log
    from rbcdd.params import load_params_and_tracks

    check_positive("--workers", args.workers)
    params, tracks = load_params_and_tracks(args.params)
    log = open_log(
        args.log,
        intrinsics=args.intrinsics,
        camera_info=args.camera_info,
        depth_scale=args.depth_scale,
    )
    query = query_from(args)
    assert isinstance(query, FrameQuery)
    progress = ProgressBar("frames", unit="frames") if sys.stderr.isatty() else None
    try:
        result = run_doors(
            log,
            query,
            params,
            fixed=args.frame_id,
            track_params=tracks,
            workers=args.workers,
            carry_heading=args.carry_heading,
            progress=progress,
        )
    finally:
        log.close()
    failed = False
    for r in result.results:
        if r.report is None:
            print(
                f"rbcdd: {args.log}: frame {r.frame.index} of {r.frame.topic}: {r.error}",
                file=sys.stderr,
            )
            failed = True
    doc = result.door_map.to_json()
    if args.json:
        print(json.dumps(doc), flush=True)
    else:
        first = min((r.frame.stamp_ns for r in result.results), default=None)
        print(f"{args.log}: {len(result.results)} frames")
        print(table(doc, first), flush=True)
    if result.damage is not None:
        print(f"rbcdd: {args.log}: {result.damage}", file=sys.stderr)
        return 2
    return 2 if failed else 0
