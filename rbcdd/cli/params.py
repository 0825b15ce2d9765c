"""``rbcdd params [--markdown]``: the default parameters as a TOML file to start from (what
``--params`` and the debugger's "Load params" read: the pipeline's sections, and the
``[tracks]`` table of ``rbcdd doors``), or as the reference tables of ``docs/method.md`` and
``docs/logs.md``."""

from __future__ import annotations

import argparse
import dataclasses

from rbcdd.params import DOOR_PARAMS, Params, TrackParams, reference_markdown, tables_toml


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
    if args.markdown:
        text = reference_markdown() + "\n" + reference_markdown(DOOR_PARAMS)
    else:
        doors = {TrackParams.section: dataclasses.asdict(TrackParams())}
        text = Params().to_toml() + "\n" + tables_toml(doors)
    print(text, end="", flush=True)
    return 0
