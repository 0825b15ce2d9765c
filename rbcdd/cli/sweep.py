"""``rbcdd sweep DIR | --protocol --grid SECTION.FIELD=V1,V2 ...``: evaluate every combination
of a parameter grid and rank them by accuracy."""

from __future__ import annotations

import argparse
from typing import Any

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


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    s = sub.add_parser(
        "sweep",
        help="evaluate every combination of a parameter grid",
        description="Evaluate every combination of the --grid axes and rank them by accuracy.",
    )
    add_eval_options(s)
    s.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="SECTION.FIELD=V1,V2",
        help='one axis of the grid, e.g. "rules.width_tol_m=0.1,0.15,0.2" (repeatable)',
    )
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rbcdd.eval import format_sweep, grid_combinations, parse_grid, sweep

    params = params_from(args)
    grid = parse_grid(args.grid, params)
    grid_combinations(grid, params)  # refuse an inconsistent combination before any work
    executor = executor_args(args)
    check_writable(args.out, "--out")
    tasks, source = eval_tasks(args)
    result = sweep(tasks, grid, params, progress=ProgressBar("sweep"), source=source, **executor)
    print(format_sweep(result), flush=True)
    if args.out:
        write_json(args.out, result.to_json())
    seen: dict[tuple[int, str | None], Any] = {}
    for entry in result.entries:
        for r in entry.report.records:
            if r.failed:
                seen.setdefault((r.task_id, r.error), r)
    return report_failures(seen.values())
