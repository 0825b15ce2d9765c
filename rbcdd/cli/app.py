"""``rbcdd app [SCAN | DIR]``: start the browser debugger (the ``app`` package) on a scan."""

from __future__ import annotations

import argparse
import importlib

from rbcdd.errors import ParamError, RbcddError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    a = sub.add_parser("app", help="open the browser debugger")
    a.add_argument("target", nargs="?", default=None, metavar="SCAN|DIR", help="scan or folder")
    a.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    a.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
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
    a.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Hand over to ``app.main.main`` with the same options."""
    try:
        server = importlib.import_module("app.main")
    except ModuleNotFoundError as exc:
        if exc.name in ("app", "app.main"):
            raise RbcddError(
                "the browser app is not available (no module app.main); "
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
    return int(server.main(argv) or 0)
