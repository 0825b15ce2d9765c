"""Robot logs on the command line: the options ``detect`` and ``doors`` share, and running the
detector over a log's frames (``rbcdd detect LOG``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rbcdd.cli.progress import ProgressBar
from rbcdd.errors import RbcddError
from rbcdd.params import Params


def add_log_options(p: argparse.ArgumentParser) -> None:
    """Which frames of a log, and how to read them."""
    g = p.add_argument_group("robot logs (ROS bags, depth images)")
    g.add_argument(
        "--topic", default=None, help="the depth topic (needed when a bag holds several)"
    )
    g.add_argument(
        "--heading-frame",
        default=None,
        metavar="FRAME",
        help="take each frame's heading from the camera's yaw in FRAME (e.g. map), from /tf",
    )
    g.add_argument(
        "--tf-tolerance-ms",
        type=float,
        default=50.0,
        metavar="MS",
        help="how far a frame's stamp may lie beyond the transforms around it (default 50)",
    )
    g.add_argument("--every", type=int, default=1, metavar="N", help="every N-th frame")
    g.add_argument("--start", type=float, default=None, metavar="S", help="from S seconds in")
    g.add_argument("--end", type=float, default=None, metavar="S", help="up to S seconds in")
    g.add_argument(
        "--intrinsics",
        default=None,
        metavar="FX,FY,CX,CY",
        help="the camera of depth images on disk, pixels",
    )
    g.add_argument(
        "--camera-info", default=None, metavar="YAML", help="...or its ROS calibration YAML"
    )
    g.add_argument(
        "--depth-scale",
        type=float,
        default=None,
        metavar="UNITS",
        help="depth image units per metre (1000: mm, the default; TUM RGB-D: 5000)",
    )


def query_from(args: argparse.Namespace) -> object:
    """The :class:`rbcdd.io.logs.FrameQuery` of the options."""
    from rbcdd.io.logs import FrameQuery

    return FrameQuery(
        topic=args.topic,
        every=args.every,
        start_s=args.start,
        end_s=args.end,
        frame=args.frame,
        heading_frame=args.heading_frame,
        tf_tolerance_ms=args.tf_tolerance_ms,
    )


def human_frame(report: dict[str, object]) -> str:
    """One frame's verdict in a line: ``LOG [topic #12 @ 3.40 s]: CLOSED DOOR ...``."""
    word = "CLOSED DOOR" if report["closed_door"] else "no closed door"
    return f"{report['file']} [{report['topic']} #{report['frame']}]: {word}: {report['reason']}"


def run_log(path: Path, args: argparse.Namespace, params: Params) -> bool:
    """``rbcdd detect LOG``: a line per frame on stdout, errors on stderr; False when any
    frame failed or the log broke off."""
    from rbcdd.io.logs import FrameQuery, LogDamaged, open_log
    from rbcdd.stream import detect_frames

    ok = True
    try:
        log = open_log(
            path,
            intrinsics=args.intrinsics,
            camera_info=args.camera_info,
            depth_scale=args.depth_scale,
        )
        query = query_from(args)
        assert isinstance(query, FrameQuery)
        topic = log.depth_topic(query.topic)
        query = FrameQuery(**{**query.__dict__, "topic": topic})
        total = log.frame_count(topic)
        progress = ProgressBar("frames", unit="frames") if sys.stderr.isatty() else None
        # the frames are decoded where they are detected: in the workers when there are several
        frames = log.frames(query, decode=False)
        results = detect_frames(frames, params, str(path), args.workers)
        for done, r in enumerate(results, start=1):
            if progress is not None:
                progress(min(done * query.every, total), total)
            if r.report is None:
                print(
                    f"rbcdd: {path}: frame {r.frame.index} of {r.frame.topic}: {r.error}",
                    file=sys.stderr,
                )
                ok = False
                continue
            print(json.dumps(r.report) if args.json else human_frame(r.report), flush=True)
    except LogDamaged as exc:
        print(f"rbcdd: {path}: {exc}", file=sys.stderr)
        return False
    except RbcddError as exc:
        print(f"rbcdd: {path}: {exc}", file=sys.stderr)
        return False
    return ok
