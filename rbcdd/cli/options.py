"""Options and checks that several subcommands share: parameters, the protocol, executors,
output files."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rbcdd.errors import ParamError, RbcddError

if TYPE_CHECKING:
    from rbcdd.eval import EvalRecord
    from rbcdd.params import Params
    from rbcdd.synth import FieldOptions, Sample

STATES_HELP = "comma-separated scene states: closed, open, half_open, wall, niche"


def finite_float(text: str) -> float:
    """argparse type: a finite number (a heading in degrees)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(
            f"heading must be a finite number of degrees; got {text!r}"
        )
    return value


def params_from(args: argparse.Namespace) -> Params:
    """The parameters of ``--params FILE.toml``, or the defaults."""
    from rbcdd.params import Params, load_params

    return load_params(args.params) if getattr(args, "params", None) else Params()


def check_positive(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise ParamError(f"{name} must be at least 1; got {value}")


def parse_states(text: str) -> tuple[str, ...]:
    """``--states closed,open``: the states, each known and none repeated."""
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


def _check_heading_error(value: float) -> None:
    if not math.isfinite(value) or not 0.0 <= value <= 90.0:
        raise ParamError(f"--heading-error must be in [0, 90] degrees; got {value}")


def add_protocol_options(p: argparse.ArgumentParser) -> None:
    """The options that choose the protocol's samples (``generate protocol``, ``eval``)."""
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
        "--heading-error-sd",
        type=float,
        default=0.0,
        metavar="DEG",
        help="reported heading off by a normal draw of this standard deviation (default 0)",
    )
    p.add_argument(
        "--no-heading",
        action="store_true",
        help="report no heading with the scans (the detector estimates it)",
    )
    p.add_argument(
        "--distance",
        default="1.5,3.5",
        metavar="NEAR,FAR",
        help="robot positions this far from the door centre, m (default 1.5,3.5; "
        "positions beyond 3.5 m are numbered after the protocol's)",
    )
    p.add_argument(
        "--sensor-height",
        default="0.6,1.3",
        metavar="LOW,HIGH",
        help="sensor height drawn uniformly in this range, m (default 0.6,1.3)",
    )
    p.add_argument(
        "--pitch-sd",
        type=float,
        default=None,
        metavar="DEG",
        help="sensor pitch drawn normally with this standard deviation, clipped to ±10° "
        "(default: uniform in ±5°)",
    )
    p.add_argument(
        "--handles",
        action="store_true",
        help="lever handles on half the leaves and kick plates on a quarter",
    )
    p.add_argument(
        "--niche-sizes",
        choices=("protocol", "every"),
        default="protocol",
        help="niches of the protocol's sizes (0.3-0.6 or 1.4-2.0 m wide) or of every size "
        "(0.3-2.0 m wide, 0.4-1.5 m tall; default protocol)",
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


def _pair(option: str, text: str) -> tuple[float, float]:
    """``--distance 1.5,5``: two finite numbers, the first at most the second."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ParamError(f"{option} must be two numbers LOW,HIGH; got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ParamError(f"{option} must be two finite numbers, LOW <= HIGH; got {text!r}")
    return lo, hi


def field_options(args: argparse.Namespace) -> FieldOptions:
    """The extended protocol's options (:class:`rbcdd.synth.FieldOptions`) of the arguments."""
    from rbcdd.synth import FieldOptions

    if args.heading_error and args.heading_error_sd:
        raise ParamError("give --heading-error or --heading-error-sd, not both")
    try:
        return FieldOptions(
            distance_m=_pair("--distance", args.distance),
            sensor_height_m=_pair("--sensor-height", args.sensor_height),
            pitch_sd_deg=args.pitch_sd,
            heading_error_sd_deg=args.heading_error_sd,
            handles=args.handles,
            niche_sizes=args.niche_sizes,
            report_heading=not args.no_heading,
        )
    except ParamError as exc:
        option = str(exc).split(" ", 1)[0].split("[", 1)[0].replace("_deg", "").replace("_m", "")
        raise ParamError(f"--{option.replace('_', '-')}: {exc}") from None


def protocol_samples(args: argparse.Namespace) -> tuple[list[Sample], dict[str, Any]]:
    """The samples the protocol options choose, and the report's ``source`` describing them."""
    from rbcdd.eval import protocol_subset

    states = parse_states(args.states)
    _check_heading_error(args.heading_error)
    check_positive("--limit", args.limit)
    check_positive("--per-negative", args.per_negative)
    field = field_options(args)
    samples = protocol_subset(
        states, args.seed, args.heading_error, args.noise, args.limit, args.per_negative, field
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
    if not field.is_protocol:
        source["field"] = {
            "distance_m": list(field.distance_m),
            "sensor_height_m": list(field.sensor_height_m),
            "pitch_sd_deg": field.pitch_sd_deg,
            "heading_error_sd_deg": field.heading_error_sd_deg,
            "handles": field.handles,
            "niche_sizes": field.niche_sizes,
            "report_heading": field.report_heading,
        }
    return samples, source


def add_eval_options(p: argparse.ArgumentParser) -> None:
    """The options of a labelled dataset and of where to run it (``eval``, ``sweep``)."""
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
    add_protocol_options(p)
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


def eval_tasks(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """The tasks of ``eval`` and ``sweep``: the protocol's samples, or scan files."""
    from rbcdd.eval import file_tasks, sample_tasks, scan_files, spread_subset

    if args.protocol and args.paths:
        raise RbcddError("give folders of scans or --protocol, not both")
    if args.protocol:
        samples, source = protocol_samples(args)
        return sample_tasks(samples), source
    if not args.paths:
        raise RbcddError("nothing to evaluate: give a folder of scans, or --protocol")
    check_positive("--limit", args.limit)
    files = scan_files(args.paths)
    files = [files[i] for i in spread_subset(len(files), args.limit)]
    source = {"kind": "files", "paths": list(args.paths), "files": len(files), "limit": args.limit}
    return file_tasks(files), source


def executor_args(args: argparse.Namespace) -> dict[str, Any]:
    """``workers`` and ``dask_address`` for :func:`rbcdd.eval.evaluate`."""
    check_positive("--workers", args.workers)
    return {"workers": args.workers, "dask_address": args.dask}


def check_writable(path: str | None, what: str) -> None:
    """Refuse, before any work, an output file whose folder does not exist."""
    if path is not None and not Path(path).resolve().parent.is_dir():
        raise RbcddError(f"{what} {path}: its folder does not exist")


def write_json(path: str, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON (no NaN), saying which file could not be written."""
    try:
        Path(path).write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise RbcddError(f"{path}: cannot write: {exc.strerror or exc}") from None


def report_failures(records: Iterable[EvalRecord]) -> int:
    """Print each failed scan's line on stderr; the exit status (2 when any failed)."""
    failed = [r for r in records if r.failed]
    for r in failed:
        print(f"rbcdd: {r.file or r.name}: {r.error or 'no verdict'}", file=sys.stderr)
    return 2 if failed else 0
