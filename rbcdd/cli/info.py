"""``rbcdd info LOG``: what a robot log holds: its topics, their types and counts, and which of
them rbcdd can read depth from (and why not)."""

from __future__ import annotations

import argparse
import json

from rbcdd.cli.logs import add_log_options
from rbcdd.errors import RbcddError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    i = sub.add_parser("info", help="list a robot log's topics and which rbcdd can read")
    i.add_argument("log", metavar="LOG", help="a ROS bag, a depth-image folder or a PNG")
    i.add_argument("--json", action="store_true", help="as one JSON object")
    add_log_options(i)
    i.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rbcdd.io.logs import open_log

    log = open_log(
        args.log,
        intrinsics=args.intrinsics,
        camera_info=args.camera_info,
        depth_scale=args.depth_scale,
    )
    topics = log.topics()
    frames = sorted(log.transforms().frames())
    if args.json:
        print(
            json.dumps(
                {
                    "log": str(args.log),
                    "topics": [t.__dict__ for t in topics],
                    "frames": frames,
                    "damage": getattr(log, "damage", None),
                }
            )
        )
        return 0
    width = max(len(t.name) for t in topics)
    print(f"{args.log}: {len(topics)} topics")
    for t in topics:
        mark = "depth, readable" if t.readable else ("not readable: " + t.why if t.why else "-")
        print(f"  {t.name:<{width}}  {t.count:>7}  {t.msgtype:<34} {mark}")
    if frames:
        print(f"transform frames: {', '.join(frames)}")
    damage = getattr(log, "damage", None)
    if damage:
        print(f"read front to back (its index is damaged); it breaks off: {damage}")
    if not any(t.readable for t in topics):
        raise RbcddError(f"{args.log}: no depth topic rbcdd can read")
    return 0
