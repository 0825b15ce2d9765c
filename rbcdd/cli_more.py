"""The ``generate``, ``eval``, ``sweep`` and ``app`` subcommands of ``rbcdd``.

:func:`register` adds them to the parser of :mod:`rbcdd.cli`. Each command reports progress
on stderr (:class:`ProgressBar`), prints its tables on stdout and raises
:class:`~rbcdd.errors.RbcddError` for anything that is the input's fault, which the CLI prints
as one line before exiting with status 2.

``rbcdd eval --protocol`` sends :class:`rbcdd.synth.Sample` objects to the workers, which
simulate and score the scans without writing them; ``rbcdd eval DIR`` scores scan files with
ground-truth sidecars (``rbcdd generate protocol DIR`` writes such a folder).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from rbcdd.errors import ParamError, RbcddError

if TYPE_CHECKING:
    from rbcdd.params import Params

STATES_HELP = "comma-separated scene states: closed, open, half_open, wall, niche"


class ProgressBar:
    """A progress bar on a stream (stderr by default), as a ``progress(done, total)`` callback.

    On a terminal it redraws one line in place, at most every ``min_interval_s``; otherwise
    (a log file, a pipe) it writes a line every ``step`` of the way (5% by default), so logs stay
    short.

    Parameters
    ----------
    label : what is being counted ("eval", "generate").
    stream : where to write; default ``sys.stderr``.
    step : fraction of the total between lines when the stream is not a terminal.
    min_interval_s : least time between redraws on a terminal, seconds.
    """

    def __init__(
        self,
        label: str,
        stream: IO[str] | None = None,
        step: float = 0.05,
        min_interval_s: float = 0.1,
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self.step = step
        self.min_interval_s = min_interval_s
        self.t0 = time.perf_counter()
        self._last_draw = -math.inf
        self._last_step = -1
        self._finished = False

    def _text(self, done: int, total: int) -> str:
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.nan
        eta_s = "" if math.isnan(eta) or done >= total else f", ETA {_clock(eta)}"
        return f"{done}/{total} ({100 * done / total:.0f}%), {rate:.2f} scans/s{eta_s}"

    def __call__(self, done: int, total: int) -> None:
        """Report that ``done`` of ``total`` items are finished."""
        if total <= 0 or self._finished:
            return
        now = time.perf_counter()
        final = done >= total
        if self.tty:
            if not final and now - self._last_draw < self.min_interval_s:
                return
            width = 30
            filled = round(width * done / total)
            bar = "#" * filled + "-" * (width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {self._text(done, total)}\x1b[K")
            if final:
                self.stream.write("\n")
        else:
            k = math.floor(done / total / self.step + 1e-9)
            if k <= self._last_step and not (final and k > self._last_step):
                return
            self._last_step = k
            self.stream.write(f"{self.label}: {self._text(done, total)}\n")
        self._last_draw = now
        self._finished = final
        self.stream.flush()


def _clock(seconds: float) -> str:
    s = round(seconds)
    return (
        f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


# --------------------------------------------------------------------------------------------
# Argument helpers


def _states(text: str) -> tuple[str, ...]:
    from rbcdd.synth import STATES

    states = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in states if s not in STATES]
    if unknown or not states:
        raise ParamError(
            f"--states: unknown state {', '.join(map(repr, unknown)) or '(none given)'}; "
            f"use {', '.join(STATES)}"
        )
    if len(set(states)) != len(states):
        raise ParamError(f"--states repeats a state: {text!r}")
    return states


def _check_positive(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise ParamError(f"{name} must be at least 1; got {value}")


def _check_heading_error(value: float) -> None:
    if not math.isfinite(value) or not 0.0 <= value <= 90.0:
        raise ParamError(f"--heading-error must be in [0, 90] degrees; got {value}")


def _add_protocol_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="protocol seed (default 0)")
    p.add_argument(
        "--states",
        default="closed,open,half_open,wall,niche",
        help=STATES_HELP + " (default: all five)",
    )
    p.add_argument(
        "--heading-error",
        type=float,
        default=0.0,
        metavar="DEG",
        help="reported heading off by a uniform draw in ±DEG (default 0)",
    )
    p.add_argument(
        "--noise",
        choices=("kinect", "gaussian", "none"),
        default="kinect",
        help="sensor noise model (default kinect)",
    )
    p.add_argument(
        "--limit",
        type=int,
        default=None,
        metavar="N",
        help="at most N scans, spread over the states and the grid",
    )
    p.add_argument(
        "--per-negative",
        type=int,
        default=None,
        metavar="N",
        help="every closed-door position, but only N (seeded) of each state without one",
    )


def _add_eval_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "paths",
        nargs="*",
        metavar="DIR",
        help="folders (or files) of scans with ground-truth sidecars",
    )
    p.add_argument(
        "--protocol",
        action="store_true",
        help="evaluate the simulated protocol, generated on the fly by the workers",
    )
    _add_protocol_options(p)
    p.add_argument("--params", default=None, metavar="FILE.toml", help="parameter file (TOML)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="local worker processes (default 1: this process)",
    )
    ex.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run on an existing Dask cluster, e.g. tcp://HOST:8786",
    )
    p.add_argument("--out", default=None, metavar="FILE.json", help="write the results as JSON")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``generate``, ``eval``, ``sweep`` and ``app`` to the ``rbcdd`` subparsers."""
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
    _add_protocol_options(gp)
    gp.add_argument(
        "--format",
        choices=("pcd", "npz"),
        default="pcd",
        help="scan file format (both keep the 640x480 organization; default pcd)",
    )
    gp.set_defaults(func=cmd_generate_protocol)

    e = sub.add_parser(
        "eval",
        help="score the detector on a labelled dataset",
        description="Score the detector on scans with ground truth: a folder of scan files "
        "with sidecars, or the simulated protocol (--protocol).",
    )
    _add_eval_options(e)
    e.add_argument("--plot", default=None, metavar="FILE.png", help="draw the detection-rate map")
    e.set_defaults(func=cmd_eval)

    s = sub.add_parser(
        "sweep",
        help="evaluate every combination of a parameter grid",
        description="Evaluate every combination of the --grid axes and rank them by accuracy.",
    )
    _add_eval_options(s)
    s.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="SECTION.FIELD=V1,V2",
        help='one axis of the grid, e.g. "rules.width_tol_m=0.1,0.15,0.2" (repeatable)',
    )
    s.set_defaults(func=cmd_sweep)

    a = sub.add_parser("app", help="open the browser debugger")
    a.add_argument("target", nargs="?", default=None, metavar="SCAN|DIR", help="scan or folder")
    a.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    a.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    a.add_argument(
        "--eval",
        default=None,
        metavar="REPORT.json",
        help="an `rbcdd eval` report for the failures tab",
    )
    a.add_argument(
        "--max-upload-mb",
        type=float,
        default=64.0,
        metavar="MB",
        help="largest upload (default 64)",
    )
    a.set_defaults(func=cmd_app)


# --------------------------------------------------------------------------------------------
# Commands


def _protocol_samples(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    from rbcdd.evaluate import protocol_subset

    states = _states(args.states)
    _check_heading_error(args.heading_error)
    _check_positive("--limit", args.limit)
    _check_positive("--per-negative", args.per_negative)
    samples = protocol_subset(
        states, args.seed, args.heading_error, args.noise, args.limit, args.per_negative
    )
    source = {
        "kind": "protocol",
        "seed": args.seed,
        "states": list(states),
        "heading_error_deg": args.heading_error,
        "noise": args.noise,
        "limit": args.limit,
        "per_negative": args.per_negative,
    }
    return samples, source


def cmd_generate_protocol(args: argparse.Namespace) -> int:
    """``rbcdd generate protocol OUT``: simulate and write the protocol, print Table 1."""
    from collections import Counter

    from rbcdd.synth import format_table1, table1, write_protocol

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RbcddError(f"{out}: exists and is not a folder")
    samples, _ = _protocol_samples(args)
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
    return 0


def _tasks(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    from rbcdd.evaluate import file_tasks, sample_tasks, scan_files, spread_subset

    if args.protocol and args.paths:
        raise RbcddError("give folders of scans or --protocol, not both")
    if args.protocol:
        samples, source = _protocol_samples(args)
        return sample_tasks(samples), source
    if not args.paths:
        raise RbcddError("nothing to evaluate: give a folder of scans, or --protocol")
    _check_positive("--limit", args.limit)
    files = scan_files(args.paths)
    files = [files[i] for i in spread_subset(len(files), args.limit)]
    source = {"kind": "files", "paths": list(args.paths), "files": len(files), "limit": args.limit}
    return file_tasks(files), source


def _params(args: argparse.Namespace) -> Params:
    from rbcdd.params import Params, load_params

    return load_params(args.params) if args.params else Params()


def _executor_args(args: argparse.Namespace) -> dict[str, Any]:
    _check_positive("--workers", args.workers)
    return {"workers": args.workers, "dask_address": args.dask}


def _check_writable(path: str | None, what: str) -> None:
    if path is not None and not Path(path).resolve().parent.is_dir():
        raise RbcddError(f"{what} {path}: its folder does not exist")


def _check_image_suffix(path: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FigureCanvasAgg.get_supported_filetypes():
        raise RbcddError(
            f"--plot {path}: cannot draw a .{suffix or '(none)'} image; use .png, .svg or .pdf"
        )


def _write_json(path: str, data: dict[str, Any]) -> None:
    try:
        Path(path).write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise RbcddError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _report_failures(records: Any) -> int:
    failed = [r for r in records if r.failed]
    for r in failed:
        print(f"rbcdd: {r.file or r.name}: {r.error or 'no verdict'}", file=sys.stderr)
    return 2 if failed else 0


def cmd_eval(args: argparse.Namespace) -> int:
    """``rbcdd eval``: score a dataset, print the tables, optionally write JSON and a plot."""
    from rbcdd.evaluate import evaluate, format_report, plot_heatmap

    params = _params(args)
    executor = _executor_args(args)
    _check_writable(args.out, "--out")
    _check_writable(args.plot, "--plot")
    if args.plot:
        _check_image_suffix(args.plot)
    tasks, source = _tasks(args)
    report = evaluate(tasks, params, progress=ProgressBar("eval"), source=source, **executor)
    print(format_report(report), flush=True)
    if args.out:
        _write_json(args.out, report.to_json())
    if args.plot:
        try:
            plot_heatmap(report, args.plot)
        except OSError as exc:
            raise RbcddError(f"{args.plot}: cannot write the plot: {exc.strerror or exc}") from None
    return _report_failures(report.records)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``rbcdd sweep``: evaluate every grid combination, print them ranked by accuracy."""
    from rbcdd.evaluate import format_sweep, grid_combinations, parse_grid, sweep

    params = _params(args)
    grid = parse_grid(args.grid, params)
    grid_combinations(grid, params)  # refuse an inconsistent combination before any work
    executor = _executor_args(args)
    _check_writable(args.out, "--out")
    tasks, source = _tasks(args)
    result = sweep(tasks, grid, params, progress=ProgressBar("sweep"), source=source, **executor)
    print(format_sweep(result), flush=True)
    if args.out:
        _write_json(args.out, result.to_json())
    seen: dict[tuple[int, str | None], Any] = {}
    for entry in result.entries:
        for r in entry.report.records:
            if r.failed:
                seen.setdefault((r.task_id, r.error), r)
    return _report_failures(seen.values())


def cmd_app(args: argparse.Namespace) -> int:
    """``rbcdd app``: hand over to the browser debugger, ``app.server.main``."""
    import importlib

    try:
        server = importlib.import_module("app.server")
    except ModuleNotFoundError as exc:
        if exc.name in ("app", "app.server"):
            raise RbcddError(
                "the browser app is not available (no module app.server); "
                "install rbcdd from its source tree: pip install -e ."
            ) from None
        package = (exc.name or "?").split(".")[0]
        raise RbcddError(
            f"the browser app needs {exc.name}, which is not installed: pip install {package}"
        ) from None
    if not 0 <= args.port <= 65535:
        raise ParamError(f"--port must be in [0, 65535] (0 picks a free one); got {args.port}")
    argv = [] if args.target is None else [args.target]
    argv += ["--host", args.host, "--port", str(args.port)]
    if args.eval is not None:
        argv += ["--eval", args.eval]
    argv += ["--max-upload-mb", str(args.max_upload_mb)]
    result = server.main(argv)
    return int(result or 0)
