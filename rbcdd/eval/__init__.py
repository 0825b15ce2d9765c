"""Evaluation at scale: datasets, per-scan records, executors, the report, sweeps and plots.

The package follows the work's flow, one module a step:

- :mod:`rbcdd.eval.dataset`: what is evaluated (:class:`EvalTask`: a scan file with a
  ground-truth sidecar, or a simulated :class:`rbcdd.synth.Sample`) and its :class:`Truth`;
- :mod:`rbcdd.eval.records`: one scan's verdict scored against its truth (:class:`EvalRecord`);
- :mod:`rbcdd.eval.executors`: running the tasks serially, on local processes or on a Dask
  cluster (:func:`run_tasks`);
- :mod:`rbcdd.eval.report`: :func:`evaluate` and the :class:`EvalReport` with every metric,
  written and read as JSON (``rbcdd-eval/1``);
- :mod:`rbcdd.eval.sweep`: every combination of a parameter grid (:func:`sweep`);
- :mod:`rbcdd.eval.text` and :mod:`rbcdd.eval.plots`: the tables and the figure for people.

Nothing here prints: progress goes through a ``progress(done, total)`` callback, and the text
functions return strings. Regions and bands come from :mod:`rbcdd.regions`.
"""

from __future__ import annotations

from rbcdd.eval.dataset import (
    NEGATIVE_STATES,
    EvalTask,
    Truth,
    file_tasks,
    protocol_subset,
    sample_tasks,
    scan_files,
    spread_subset,
    truth_from_sidecar,
)
from rbcdd.eval.executors import (
    Progress,
    run_task,
    run_tasks,
)
from rbcdd.eval.plots import (
    heatmap_figure,
    plot_heatmap,
)
from rbcdd.eval.records import (
    DecidingRule,
    EvalRecord,
    record_from_result,
)
from rbcdd.eval.report import (
    REPORT_FORMAT,
    Cell,
    EvalReport,
    EvaluationInterrupted,
    evaluate,
    read_report,
)
from rbcdd.eval.sweep import (
    SweepEntry,
    SweepResult,
    grid_combinations,
    parse_grid,
    parse_grid_spec,
    sweep,
)
from rbcdd.eval.text import (
    describe_source,
    format_grid,
    format_report,
    format_sweep,
    format_table2,
)

__all__ = [
    "NEGATIVE_STATES",
    "REPORT_FORMAT",
    "Cell",
    "DecidingRule",
    "EvalRecord",
    "EvalReport",
    "EvalTask",
    "EvaluationInterrupted",
    "Progress",
    "SweepEntry",
    "SweepResult",
    "Truth",
    "describe_source",
    "evaluate",
    "file_tasks",
    "format_grid",
    "format_report",
    "format_sweep",
    "format_table2",
    "grid_combinations",
    "heatmap_figure",
    "parse_grid",
    "parse_grid_spec",
    "plot_heatmap",
    "protocol_subset",
    "read_report",
    "record_from_result",
    "run_task",
    "run_tasks",
    "sample_tasks",
    "scan_files",
    "spread_subset",
    "sweep",
    "truth_from_sidecar",
]
