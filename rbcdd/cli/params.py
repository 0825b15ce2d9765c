"""``rbcdd params [--markdown]``: the default parameters as a TOML file to start from (what
``--params`` and the debugger's "Load params" read), or as the reference tables of
``docs/method.md``."""

from __future__ import annotations

import argparse

from rbcdd.params import Params, reference_markdown


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "params",
        help="print the default parameters (TOML), or their reference (--markdown)",
    )
    p.add_argument(
        "--markdown", action="store_true", help="every parameter's default, unit, range and use"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(reference_markdown() if args.markdown else Params().to_toml(), end="", flush=True)
    return 0
