"""What a run folder holds for analysis: file names and the columns of the evaluation tables.

This module imports neither torch nor the Rust core, so `rsd analyze` stays light. It is the contract
between the writers (`rsd.training.trainer`, `rsd.evaluation.run`) and the readers (`rsd.analysis`, `rsd.viz.plots`).

Files of one run folder (see also `rsd.storage.runlog`)::

    config.json        {"rsd_version", "torch_version", "config_hash", "created", "config": {...TrainConfig}}
    metrics.parquet    one row per epoch (columns below); evaluation columns only on evaluation epochs
    eval.parquet       written by `rsd eval`: one row per evaluated trajectory (CoverCoords) or goal (zero-shot)
    population.parquet RSD only: the population P_z at each evaluated epoch (one row per member)
    pictures/          PNG files
    NAME.sha256        the checksum of each table above (sha256sum format; see rsd.storage.runfiles)
    .lock              held by the process training or evaluating the run
    discarded-TIME/    what `rsd train --resume RUN --restart` moved aside instead of overwriting

metrics.parquet columns used by analysis
    epoch (int, epochs trained: the first epoch's row says 1), env_steps (int, after the epoch), wall_time (s since the run began),
    eval_cover_coords_authors / eval_cover_coords_metra (CoverCoords of the periodic evaluation, by
    protocol; null on epochs without evaluation), eval_fd_{variant} / eval_ar_{variant} (zero-shot FD and
    AR when the periodic evaluation runs goals, `eval_zero_shot`), and for RSD (null where not computed that epoch):
    regret_mean, regret_std (the regret's spread over the skills it was estimated for), population_size, population_entropy (entropy of P_z), gen_entropy, gen_kl,
    gen_confidence, gen_loss, stage_boundary (1.0 on the epochs a stage ended), population_weight_evenness;
    for every method repr_extent and repr_effective_rank of the epoch's final-state representations
    (rsd.training.diagnostics: a collapsed seed shows an effective rank near 1); on the kitchen
    eval_kitchen_tasks, eval_kitchen_tasks_all and eval_kitchen_<task> (rsd.evaluation.kitchen).

eval.parquet columns
    common:  run (folder name), env, method, seed, epoch (checkpoint epoch: epochs trained), env_steps,
             task ("cover" | "goal"), protocol, index (trajectory or goal number), evaluated_at (ISO time)
    cover:   protocol "authors" | "metra"; skill (list of float); cell_x, cell_y (list of int: the
             distinct floor cells this trajectory visited, initial state excluded); final_x, final_y.
             CoverCoords of an evaluation = number of distinct (cell_x, cell_y) pairs over its rows.
    goal:    protocol = the zero-shot variant ("rsd", "metra-f", "metra-d", "lsd-f", "lsd-d", "diayn",
             "dads"); goal_x, goal_y, final_distance (native units), success (bool), arrival_step (int,
             null when never within the threshold), threshold, success_rule ("early-stop" |
             "final-distance"), final_x, final_y.
             FD = mean final_distance, AR = mean success over the rows of one evaluation.
    Columns of the other task are null. One evaluation = the rows sharing (run, epoch, task, protocol,
    success_rule); re-evaluating replaces those rows.

population.parquet columns
    run, epoch, env_steps, member (id), weight, mean (list of float), std (list of float); written at every
    evaluation of an RSD run (periodic or `rsd eval`), one block of rows per evaluated epoch
"""

from __future__ import annotations

from typing import Any

from rsd._gym_ids import KITCHEN_TASKS
from rsd.config import COVER_PROTOCOLS, SUCCESS_RULES  # noqa: F401  (part of the schema)

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.parquet"
METRICS_CSV = "metrics.csv"
EVAL_FILE = "eval.parquet"
POPULATION_FILE = "population.parquet"
PICTURES_DIR = "pictures"
CHECKPOINT_DIR = "checkpoints"
#: held (flock) by the process that trains or evaluates the run; holds that process's pid
LOCK_FILE = ".lock"
#: where `rsd train --resume --restart` moves what it would otherwise overwrite
DISCARDED_DIR = "discarded"
#: the tables that are written with a ``NAME.sha256`` checksum beside them (rsd.storage.runfiles)
CHECKSUMMED_FILES = (METRICS_FILE, METRICS_CSV, EVAL_FILE, POPULATION_FILE)

GOAL_PROTOCOLS = ("rsd", "metra-f", "metra-d", "lsd-f", "lsd-d", "diayn", "dads")


def cover_column(protocol: str) -> str:
    """The metrics.parquet column of the periodic CoverCoords under `protocol`."""
    if protocol not in COVER_PROTOCOLS:
        raise ValueError(f"unknown CoverCoords protocol {protocol!r}; valid: {', '.join(COVER_PROTOCOLS)}")
    return f"eval_cover_coords_{protocol}"


#: The key of one evaluation inside eval.parquet.
EVAL_KEY = ("run", "epoch", "task", "protocol", "success_rule")


def eval_schema() -> dict[str, Any]:
    """The polars schema of eval.parquet (one frame holds both tasks; the other task's columns are null)."""
    import polars as pl

    return {
        "run": pl.String, "env": pl.String, "method": pl.String, "seed": pl.Int64, "epoch": pl.Int64,
        "env_steps": pl.Int64, "task": pl.String, "protocol": pl.String, "index": pl.Int64,
        "evaluated_at": pl.String,
        "skill": pl.List(pl.Float64), "cell_x": pl.List(pl.Int64), "cell_y": pl.List(pl.Int64),
        "goal_x": pl.Float64, "goal_y": pl.Float64, "final_distance": pl.Float64, "success": pl.Boolean,
        "arrival_step": pl.Int64, "threshold": pl.Float64, "success_rule": pl.String,
        "final_x": pl.Float64, "final_y": pl.Float64, "kitchen_tasks": pl.List(pl.String),
    }


def population_schema() -> dict[str, Any]:
    import polars as pl

    return {"run": pl.String, "epoch": pl.Int64, "env_steps": pl.Int64, "member": pl.Int64, "weight": pl.Float64,
            "mean": pl.List(pl.Float64), "std": pl.List(pl.Float64)}


#: The kitchen's seven tasks, in the order of the evaluation columns (rsd._gym_ids, beside the built-in envs' table,
#: so that analysis reads eval.parquet's kitchen rows without importing MuJoCo); the first six are METRA's score.
KITCHEN_SCORED_TASKS: tuple[str, ...] = KITCHEN_TASKS[:6]
