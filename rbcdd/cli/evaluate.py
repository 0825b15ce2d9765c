"""``rbcdd eval DIR | --protocol``: score the detector on scans with ground truth.

The simulated protocol (``--protocol``) is generated on the fly by the workers, which send back
only small records; a folder is scored from its scans' sidecars. Prints the report's tables,
and writes its JSON (``--out``) and its figure (``--plot``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rbcdd.cli.options import (
    add_eval_options,
    check_writable,
    eval_tasks,
    executor_args,
    params_from,
    report_failures,
    write_json,
)
from rbcdd.cli.progress import ProgressBar
from rbcdd.errors import RbcddError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    e = sub.add_parser(
        "eval",
        help="score the detector on a labelled dataset",
        description="Score the detector on scans with ground truth: a folder of scan files "
        "with sidecars, or the simulated protocol (--protocol).",
    )
    add_eval_options(e)
    e.add_argument("--plot", default=None, metavar="FILE.png", help="draw the detection-rate map")
    e.set_defaults(func=run)


def _check_image_suffix(path: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FigureCanvasAgg.get_supported_filetypes():
        raise RbcddError(
            f"--plot {path}: cannot draw a .{suffix or '(none)'} image; use .png, .svg or .pdf"
        )


def run(args: argparse.Namespace) -> int:
    from rbcdd.eval import EvaluationInterrupted, evaluate, format_report, plot_heatmap
    from rbcdd.eval.drives import find_drives

    if not args.protocol and (drives := find_drives(args.paths)):
        return run_drives(args, drives)
    params = params_from(args)
    executor = executor_args(args)
    check_writable(args.out, "--out")
    check_writable(args.plot, "--plot")
    if args.plot:
        _check_image_suffix(args.plot)
    tasks, source = eval_tasks(args)
    try:
        report = evaluate(tasks, params, progress=ProgressBar("eval"), source=source, **executor)
    except EvaluationInterrupted as stop:
        # what finished is kept: printed, and written to --out marked partial
        partial = stop.report
        print(format_report(partial), flush=True)
        where = ""
        if args.out:
            write_json(args.out, partial.to_json())
            where = f"; they are in {args.out}, marked partial"
        print(
            f"rbcdd: interrupted: {len(partial.records)} of {partial.planned} scans had "
            f"finished{where}",
            file=sys.stderr,
        )
        return 130
    print(format_report(report), flush=True)
    if args.out:
        write_json(args.out, report.to_json())
    if args.plot:
        try:
            plot_heatmap(report, args.plot)
        except OSError as exc:
            raise RbcddError(f"{args.plot}: cannot write the plot: {exc.strerror or exc}") from None
    return report_failures(report.records)


def run_drives(args: argparse.Namespace, drives: list[Path]) -> int:
    """``rbcdd eval`` on simulated drives: door tracks and frame verdicts against their truth."""
    from rbcdd.eval.drives import evaluate_drives, format_drives
    from rbcdd.params import load_params_and_tracks

    if args.dask or args.plot:
        raise RbcddError("drives are scored on local workers (--workers), with no --plot")
    params, tracks = load_params_and_tracks(args.params)
    executor_args(args)
    check_writable(args.out, "--out")
    report = evaluate_drives(
        drives, params, tracks, args.workers, ProgressBar("eval", unit="frames")
    )
    print(format_drives(report), flush=True)
    if args.out:
        write_json(args.out, report)
    failed = False
    for d in report["drives"]:
        for mode, why in d.get("damage", {}).items():
            print(f"rbcdd: {d['drive']}: {why} ({mode} heading)", file=sys.stderr)
            failed = True
        lost = sum(f["failed"] for f in d["frames"].values())
        if lost:
            print(f"rbcdd: {d['drive']}: {lost} frames failed", file=sys.stderr)
            failed = True
    return 2 if failed else 0
