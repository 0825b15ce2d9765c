"""The ``rbcdd`` command line: ``detect``, ``generate``, ``eval``, ``sweep`` and ``app``.

Errors that are the input's fault print one line naming the file and the problem, and the
command exits with status 2 after processing every other input; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from rbcdd.errors import RbcddError
from rbcdd.params import Params, load_params


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(
            f"heading must be a finite number of degrees; got {text!r}"
        )
    return value


def _params_from(args: argparse.Namespace) -> Params:
    return load_params(args.params) if getattr(args, "params", None) else Params()


def expand_paths(paths: Sequence[str]) -> list[Path]:
    """Files as given, and the scan files inside any folder given (sorted)."""
    from rbcdd.scan import SCAN_SUFFIXES

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.suffix.lower() in SCAN_SUFFIXES and q.is_file()
            )
            out.extend(found or [p])  # an empty folder stays, to be reported as such
        else:
            out.append(p)
    return out


def _human(report: dict[str, object]) -> str:
    lines = [f"{report['file']}: {'CLOSED DOOR' if report['closed_door'] else 'no closed door'}"]
    for d in report["doors"]:  # type: ignore[attr-defined]
        c = ", ".join(f"{v:+.2f}" for v in d["center_sensor"])
        cl = [s for s, v in d["clipped"].items() if v]
        lines.append(
            f"  door at ({c}) m, {d['width_m']:.2f} m x {d['height_m']:.2f} m"
            + (f", clipped {'/'.join(cl)}" if cl else "")
        )
    lines.append(f"  {report['reason']}")
    lines += [f"  note: {n}" for n in report.get("notes", [])]  # type: ignore[attr-defined]
    lines.append(
        f"  heading {report['heading_deg']:.1f}° ({report['heading_source']}), "
        f"{report['n_planes']} planes, {report['timings_ms']['total']:.0f} ms"  # type: ignore[index]
    )
    return "\n".join(lines)


def cmd_detect(args: argparse.Namespace) -> int:
    from rbcdd.errors import ScanError
    from rbcdd.pipeline import detect, to_json
    from rbcdd.scan import SCAN_SUFFIXES, load_scan

    params = _params_from(args)
    failed = False
    for path in expand_paths(args.paths):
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
        if args.json:
            print(json.dumps(report), flush=True)
        else:
            print(_human(report), flush=True)
    return 2 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rbcdd", description="Rule-based closed-door detection in RGB-D point clouds."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    d = sub.add_parser("detect", help="decide whether each scan shows a closed door")
    d.add_argument("paths", nargs="+", help="scan files (.pcd .ply .xyz .npz) or folders of them")
    d.add_argument(
        "--heading",
        type=_finite_float,
        default=None,
        help="robot heading in degrees (CCW about +z)",
    )
    d.add_argument(
        "--frame", choices=("body", "optical"), default=None, help="frame the files are stored in"
    )
    d.add_argument("--params", default=None, help="parameter file (TOML)")
    d.add_argument("--json", action="store_true", help="one JSON object per input per line")
    d.set_defaults(func=cmd_detect)

    _add_more_commands(sub)
    return parser


def _add_more_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Subcommands that live in their own modules (generation, evaluation, the app)."""
    try:
        from rbcdd import cli_more
    except ImportError:  # pragma: no cover - only while a module is being written
        return
    cli_more.register(sub)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except RbcddError as exc:
        print(f"rbcdd: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rbcdd: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader (`| head`) went away: stop quietly, as Unix tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
