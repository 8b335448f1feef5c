"""Tables and curves over many run folders, from their files alone (polars + numpy; no torch).

`rsd analyze` is a thin layer over this module. The run-folder files and their columns are the contract
of :mod:`rsd.storage.results`; nothing here imports torch, so analysing hundreds of runs costs no GPU stack.

Typical use::

    runs = load_runs(["runs/"])                       # every run folder below runs/; broken ones in runs.skipped
    curves = coverage_curves(runs)                    # Fig. 4: CoverCoords over env steps per (env, method)
    table = cover_at_steps(runs, [1_000_000, 2e6])    # CoverCoords at given steps
    zs = zero_shot_table(runs)                        # Table 1: FD and AR per (env, method, protocol)

Statistics rules (docs/analysis.md says the same with examples):

* The unit is the run (normally one seed). Every aggregate is the mean and the *sample* standard deviation
  (``ddof=1``) over the runs of a group, with ``n_seeds`` = the number of runs that contributed. With one run
  the std is null (undefined), never 0, so a single seed is not mistaken for a perfectly stable result.
* Curves, ``align="exact"`` (default): a point at ``env_steps`` S averages the runs that evaluated at exactly
  S; runs evaluated on other step grids or still in progress simply do not contribute there (see
  ``n_seeds``). ``align="carry"``: every run contributes at every step of its group's union grid, with its
  last evaluation at or before that step, as long as the run has trained to that step.
* At N steps: per run the last evaluation at or before N env steps, counted only when the run has trained to
  at least N env steps (so a run still in progress is not reported at a step it has not reached).
* Zero-shot and eval.parquet CoverCoords: per run the latest evaluated epoch of each protocol (and success
  rule); FD = mean final_distance and AR = mean success over that evaluation's goals; then mean ± std over
  runs. CoverCoords from eval.parquet = distinct (cell_x, cell_y) pairs over the rows of one evaluation.
"""

from rsd.analysis.load import (
    ALIGN_RULES,
    CORE_METRICS,
    IDENTITY_COLUMNS,
    LEGACY_COVER_COLUMN,
    RUN_KEY,
    STATUS_COLUMNS,
    AnalysisError,
    Runs,
    Skipped,
    find_runs,
    load_runs,
)
from rsd.analysis.plot import plot_coverage
from rsd.analysis.tables import (
    cover_at_steps,
    cover_points,
    coverage_curves,
    eval_cover_table,
    final_cover,
    group_keys,
    kitchen_tasks_table,
    paired_at_steps,
    runs_overview,
    zero_shot_table,
)

__all__ = [
    "ALIGN_RULES",
    "AnalysisError",
    "CORE_METRICS",
    "IDENTITY_COLUMNS",
    "LEGACY_COVER_COLUMN",
    "RUN_KEY",
    "Runs",
    "STATUS_COLUMNS",
    "Skipped",
    "cover_at_steps",
    "cover_points",
    "coverage_curves",
    "eval_cover_table",
    "final_cover",
    "find_runs",
    "group_keys",
    "kitchen_tasks_table",
    "load_runs",
    "paired_at_steps",
    "plot_coverage",
    "runs_overview",
    "zero_shot_table",
]
