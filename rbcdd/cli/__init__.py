"""The ``rbcdd`` command line, one module per subcommand.

``detect`` (:mod:`rbcdd.cli.detect`, with robot logs in :mod:`rbcdd.cli.logs`), ``doors``
(:mod:`rbcdd.cli.doors`), ``info``
(:mod:`rbcdd.cli.info`), ``generate`` (:mod:`rbcdd.cli.generate`), ``eval``
(:mod:`rbcdd.cli.evaluate`), ``sweep`` (:mod:`rbcdd.cli.sweep`), ``params``
(:mod:`rbcdd.cli.params`) and ``app`` (:mod:`rbcdd.cli.app`); each module adds its parser
with ``register`` and runs it with the function it sets as ``func``. Errors that are the
input's fault print one line naming the file and the problem, and the command exits with
status 2; no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from rbcdd import __version__
from rbcdd.cli import app, detect, doors, evaluate, generate, info, params, sweep
from rbcdd.errors import RbcddError

COMMANDS = (detect, doors, info, generate, evaluate, sweep, params, app)
"""The subcommands' modules, in the order ``rbcdd --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rbcdd", description="Rule-based closed-door detection in RGB-D point clouds."
    )
    parser.add_argument("--version", action="version", version=f"rbcdd {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rbcdd.parallel import reuse_freed_memory

    parser = build_parser()
    args = parser.parse_args(argv)
    reuse_freed_memory()  # the commands stream frames and scans of the same sizes
    try:
        return int(args.func(args))
    except RbcddError as exc:
        print(f"rbcdd: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rbcdd: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader (`| head`) went away: stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


__all__ = ["COMMANDS", "build_parser", "main"]
