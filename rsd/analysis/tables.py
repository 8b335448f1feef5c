"""CoverCoords curves and tables, zero-shot tables and the paired comparison, from loaded :class:`Runs`
(the statistics rules are in :mod:`rsd.analysis`)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import polars as pl

from rsd.analysis.load import (
    ALIGN_RULES,
    KITCHEN_COLUMNS,
    LEGACY_COVER_COLUMN,
    RUN_KEY,
    STATUS_COLUMNS,
    AnalysisError,
    Runs,
)
from rsd.analysis.stats import bootstrap_mean_ci, paired_test
from rsd.storage.results import (
    COVER_PROTOCOLS,
    KITCHEN_SCORED_TASKS,
    KITCHEN_TASKS,
    cover_column,
)

# ---------------------------------------------------------------- statistics helpers


def group_keys(runs: Runs) -> list[str]:
    """The columns a table can be grouped by: run and every config field of the loaded runs."""
    return [c for c in runs.runs.columns if c not in (RUN_KEY, *STATUS_COLUMNS)]


def _check_by(runs: Runs, by: Sequence[str]) -> list[str]:
    keys = list(dict.fromkeys(by))
    if not keys:
        raise AnalysisError("group by at least one key (e.g. env, method)")
    unknown = [k for k in keys if k not in group_keys(runs)]
    if unknown:
        raise AnalysisError(f"cannot group by {', '.join(unknown)}: not a config field of the loaded runs")
    return keys


def _with_keys(frame: pl.DataFrame, runs: Runs, by: Sequence[str]) -> pl.DataFrame:
    """``frame`` (with a path column) joined with the grouping columns of its run from :attr:`Runs.runs`.

    The grouping values always come from the runs table, never from ``frame``: metrics.parquet has a
    ``buffer_size`` column (fill level) that is not the config field of that name.
    """
    body = frame.drop([c for c in by if c in frame.columns])
    return body.join(runs.runs.select(RUN_KEY, *by), on=RUN_KEY, how="inner")


def _summary(frame: pl.DataFrame, keys: Sequence[str], values: dict[str, str]) -> pl.DataFrame:
    """Per group of ``keys``: ``{name}_mean`` / ``{name}_std`` (ddof=1, null for one run) of each value column
    (``values``: output name → column; the name ``""`` gives plain mean / std), and n_seeds (runs)."""
    aggs: list[pl.Expr] = []
    for name, column in values.items():
        prefix = f"{name}_" if name else ""
        aggs += [pl.col(column).mean().alias(f"{prefix}mean"), pl.col(column).std(ddof=1).alias(f"{prefix}std")]
    aggs.append(pl.col(RUN_KEY).n_unique().cast(pl.Int64).alias("n_seeds"))
    return frame.group_by(list(keys)).agg(aggs).sort(list(keys), nulls_last=True)


def _check_protocol(protocol: str) -> None:
    if protocol not in COVER_PROTOCOLS:
        raise AnalysisError(f"unknown CoverCoords protocol {protocol!r}; valid: {', '.join(COVER_PROTOCOLS)}")


def cover_points(runs: Runs, protocol: str = "authors") -> pl.DataFrame:
    """The periodic CoverCoords evaluations of metrics.parquet: path, epoch, env_steps, cover.

    For the authors protocol the legacy column ``eval_cover_coords`` stands in where the new
    ``eval_cover_coords_authors`` is absent or null. Epochs without evaluation (null) and NaN are dropped.
    """
    _check_protocol(protocol)
    sources = [cover_column(protocol)] + ([LEGACY_COVER_COLUMN] if protocol == "authors" else [])
    present = [c for c in sources if c in runs.metrics.columns]
    if not present:
        return pl.DataFrame(schema={RUN_KEY: pl.String, "epoch": pl.Int64, "env_steps": pl.Int64, "cover": pl.Float64})
    cover = pl.coalesce([pl.col(c) for c in present]).cast(pl.Float64).alias("cover")
    points = runs.metrics.select(RUN_KEY, "epoch", "env_steps", cover)
    points = points.filter(pl.col("cover").is_not_null() & pl.col("cover").is_not_nan())
    # One value per (run, env_steps): the later epoch wins should a resumed run have logged a step twice.
    return points.unique([RUN_KEY, "env_steps"], keep="last", maintain_order=True).sort(RUN_KEY, "env_steps")


def _values_at(points: pl.DataFrame, grid: pl.DataFrame, runs: Runs, values: Sequence[str] = ("cover",),
               within: Sequence[str] = ()) -> pl.DataFrame:
    """For each row (path, ``within``…, steps) of ``grid``: the last evaluation of ``points`` at or before ``steps``
    (columns eval_steps and ``values``) with the same ``within`` keys, for runs that have trained to at least
    ``steps`` env steps; other grid rows are dropped."""
    reached = runs.runs.select(RUN_KEY, "last_env_steps")
    left = (
        grid.join(reached, on=RUN_KEY)
        .filter(pl.col("steps") <= pl.col("last_env_steps"))
        .drop("last_env_steps")
        .sort("steps")
    )
    right = points.select(RUN_KEY, *within, pl.col("env_steps").alias("eval_steps"), *values).sort("eval_steps")
    # Both sides are sorted on the step column globally, hence within every run (polars cannot check that).
    joined = left.join_asof(right, left_on="steps", right_on="eval_steps", by=[RUN_KEY, *within],
                            strategy="backward", check_sortedness=False)
    return joined.filter(pl.col(values[0]).is_not_null())


# ---------------------------------------------------------------- curves and CoverCoords tables


def coverage_curves(runs: Runs, by: Sequence[str] = ("env", "method"), protocol: str = "authors",
                    align: str = "exact") -> pl.DataFrame:
    """CoverCoords over env steps per group (Fig. 4): by…, env_steps, mean, std, n_seeds.

    ``align`` = "exact": a point averages the runs evaluated at exactly that env_steps; "carry": each run
    contributes its last evaluation at or before every step of its group's grid (the union of the group's
    evaluation steps) up to the steps it has trained to. std is the sample std (ddof=1), null for one run.
    """
    keys = _check_by(runs, by)
    if align not in ALIGN_RULES:
        raise AnalysisError(f"unknown alignment {align!r}; valid: {', '.join(ALIGN_RULES)}")
    points = _with_keys(cover_points(runs, protocol), runs, keys)
    if align == "carry":
        grid = points.select(*keys, pl.col("env_steps").alias("steps")).unique()
        run_grid = runs.runs.select(RUN_KEY, *keys).join(grid, on=keys, nulls_equal=True).select(RUN_KEY, "steps")
        values = _with_keys(_values_at(points, run_grid, runs), runs, keys)
        points = values.select(RUN_KEY, *keys, pl.col("steps").alias("env_steps"), "cover")
    return _summary(points, [*keys, "env_steps"], {"": "cover"})


def _eval_range(column: str = "eval_steps") -> list[pl.Expr]:
    return [pl.col(column).min().alias("eval_steps_min"), pl.col(column).max().alias("eval_steps_max")]


def _with_empty_groups(stats: pl.DataFrame, runs: Runs, keys: list[str], grid: pl.DataFrame | None) -> pl.DataFrame:
    """``stats`` with a row (n_seeds 0, null statistics) for every group of the loaded runs it lacks, crossed
    with ``grid`` (the steps) when given, so a group without a value shows up instead of vanishing."""
    groups = runs.runs.select(keys).unique()
    on = keys
    if grid is not None:
        groups = groups.join(grid, how="cross")
        on = [*grid.columns, *keys]
    table = groups.join(stats, on=on, how="left", nulls_equal=True).with_columns(pl.col("n_seeds").fill_null(0))
    return table.sort(on, nulls_last=True)


def _mean_intervals(values: pl.DataFrame, keys: list[str], column: str = "cover") -> pl.DataFrame:
    """Per group of ``keys``: ci_low / ci_high, the 95 % bootstrap interval of the mean (null below 2 runs)."""
    rows = []
    for group in values.group_by(keys, maintain_order=True).agg(pl.col(column)).iter_rows(named=True):
        interval = bootstrap_mean_ci(group.pop(column))
        rows.append({**group, "ci_low": interval.low if interval else None,
                     "ci_high": interval.high if interval else None})
    schema: dict[str, Any] = {**{k: values.schema[k] for k in keys}, "ci_low": pl.Float64, "ci_high": pl.Float64}
    return pl.DataFrame(rows, schema=schema)


def _cover_summary(values: pl.DataFrame, keys: list[str]) -> pl.DataFrame:
    """mean, std, n_seeds, the mean's bootstrap interval and the range of evaluation steps per group of
    ``keys`` (``values``: cover, eval_steps)."""
    stats = _summary(values, keys, {"": "cover"})
    stats = stats.join(_mean_intervals(values, keys), on=keys, how="left", nulls_equal=True)
    return stats.join(values.group_by(keys).agg(_eval_range()), on=keys, how="left", nulls_equal=True)


_COVER_TABLE_COLUMNS = ("mean", "std", "ci_low", "ci_high", "n_seeds", "eval_steps_min", "eval_steps_max")


def cover_at_steps(runs: Runs, steps: Iterable[int | float], by: Sequence[str] = ("env", "method"),
                   protocol: str = "authors") -> pl.DataFrame:
    """CoverCoords at given env steps: steps, by…, mean, std, n_seeds, eval_steps_min, eval_steps_max.

    Per run the last evaluation at or before N steps, only for runs that have trained to ≥ N steps; the
    eval_steps columns give the range of evaluation steps used. Groups no run of which reached N get a
    row with n_seeds 0 and null statistics, so a missing value is visible rather than absent.
    """
    keys = _check_by(runs, by)
    grid_steps = _steps_grid(steps)
    grid = runs.runs.select(RUN_KEY).join(grid_steps, how="cross")
    values = _with_keys(_values_at(cover_points(runs, protocol), grid, runs), runs, keys)
    table = _with_empty_groups(_cover_summary(values, ["steps", *keys]), runs, keys, grid_steps)
    return table.select("steps", *keys, *_COVER_TABLE_COLUMNS)


def final_cover(runs: Runs, by: Sequence[str] = ("env", "method"), protocol: str = "authors") -> pl.DataFrame:
    """CoverCoords of each run's last periodic evaluation, aggregated like :func:`cover_at_steps`
    (same columns; ``steps`` is null). Runs in progress contribute their latest evaluation."""
    keys = _check_by(runs, by)
    last = cover_points(runs, protocol).group_by(RUN_KEY).agg(
        pl.col("cover").sort_by("env_steps").last(), pl.col("env_steps").max().alias("eval_steps")
    )
    values = _with_keys(last, runs, keys)
    table = _with_empty_groups(_cover_summary(values, keys), runs, keys, None)
    return table.select(pl.lit(None, dtype=pl.Int64).alias("steps"), *keys, *_COVER_TABLE_COLUMNS)


def _group_label(row: dict[str, Any], keys: Sequence[str]) -> str:
    return ", ".join(f"{row[k]}" for k in keys)


#: What :func:`paired_at_steps` compares: CoverCoords, the kitchen's tasks completed (METRA's six), or
#: zero-shot AR.
PAIRED_SCORES: tuple[str, ...] = ("cover", "kitchen", "ar")


def paired_at_steps(runs: Runs, steps: Iterable[int | float], by: Sequence[str] = ("env", "method"),
                    protocol: str = "authors", score: str = "cover") -> pl.DataFrame:
    """Every two groups of ``by`` compared seed by seed at each N env steps (CoverCoords, as in
    :func:`cover_at_steps`; with ``score="kitchen"`` the tasks completed, as in :func:`kitchen_tasks_table`;
    with ``score="ar"`` zero-shot AR, as in :func:`zero_shot_table`): steps, env, a, b, n_pairs, mean_diff
    (a − b), ci_low, ci_high, p_value, wins, losses; for AR also success_rule.

    Groups are compared within one env (when env is a key); a seed counts when both groups have a run of
    it that reached N steps (a group with two runs of one seed is refused). For AR a group is the ``by`` keys and
    the zero-shot protocol (so RSD's ``rsd`` pairs with METRA's ``metra-d``), compared within one success rule.
    mean_diff's interval is the 95 % bootstrap of the mean difference; p_value is the exact paired sign-flip
    permutation test (:func:`rsd.analysis.stats.paired_test`). Pairs with no common seed are left out.
    """
    keys = _check_by(runs, by)
    if "seed" in keys:
        raise AnalysisError("a paired comparison pairs runs by seed: leave seed out of --by")
    if score not in PAIRED_SCORES:
        raise AnalysisError(f"unknown score {score!r}; valid: {', '.join(PAIRED_SCORES)}")
    grid_steps = _steps_grid(steps)
    zero_shot = ("protocol", "success_rule") if score == "ar" else ()
    if score == "ar":
        values = _zero_shot_at(runs, grid_steps).rename({"ar": "cover"})
    else:
        grid = runs.runs.select(RUN_KEY).join(grid_steps, how="cross")
        values = _values_at(cover_points(runs, protocol) if score == "cover" else _kitchen_points(runs), grid, runs)
    values = values.join(runs.runs.select(RUN_KEY, "seed", *keys), on=RUN_KEY, how="inner")
    twice = values.group_by(["steps", *keys, *zero_shot, "seed"]).len().filter(pl.col("len") > 1)
    if twice.height:
        row = twice.row(0, named=True)
        raise AnalysisError(
            f"group {_group_label(row, keys)!r} has {row['len']} runs of seed {row['seed']}: a paired comparison "
            "needs one run per seed (split them with --by, e.g. --by env,method,<the field that differs>)"
        )
    within = [k for k in keys if k == "env"]
    labels = [k for k in keys if k != "env"] or keys
    if score == "ar":
        labels, within = [*labels, "protocol"], [*within, "success_rule"]
    rows: list[dict[str, Any]] = []
    for (n_steps, *outer), part in values.group_by(["steps", *within], maintain_order=True):
        env = [v for k, v in zip(within, outer, strict=True) if k == "env"]
        rule = {"success_rule": outer[-1]} if score == "ar" else {}
        groups = {}
        for group_key, members in part.group_by(labels, maintain_order=True):
            label = ", ".join(str(v) for v in group_key)
            groups[label] = dict(zip(members["seed"].to_list(), members["cover"].to_list(), strict=True))
        names = sorted(groups)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                seeds = sorted(set(groups[a]) & set(groups[b]))
                if not seeds:
                    continue
                test = paired_test([groups[a][s] for s in seeds], [groups[b][s] for s in seeds])
                rows.append({"steps": n_steps, "env": env[0] if env else None, **rule, "a": a, "b": b,
                             **test._asdict()})
    schema = {"steps": pl.Int64, "env": pl.String, **({"success_rule": pl.String} if score == "ar" else {}),
              "a": pl.String, "b": pl.String, "n_pairs": pl.Int64, "mean_diff": pl.Float64, "ci_low": pl.Float64,
              "ci_high": pl.Float64, "p_value": pl.Float64, "wins": pl.Int64, "losses": pl.Int64}
    table = pl.DataFrame(rows, schema=schema)
    return table.with_columns(pl.col("ci_low").fill_nan(None), pl.col("ci_high").fill_nan(None)).sort(
        [c for c in ("steps", "env", "success_rule", "a", "b") if c in schema], nulls_last=True)


def kitchen_tasks_table(runs: Runs, steps: Iterable[int | float] | None = None,
                        by: Sequence[str] = ("env", "method")) -> pl.DataFrame:
    """The paper's kitchen table: tasks completed (METRA's six; and of all seven) per group, at each N env steps
    (the last evaluation at or before N, runs trained to >= N) or, with ``steps`` None, at each run's last
    evaluation: steps, by…, tasks_mean, tasks_std, tasks_ci_low, tasks_ci_high, tasks_all_mean, tasks_all_std,
    ``rate_<task>`` for each of the seven tasks (the fraction of the group's seeds whose evaluation completed it;
    null for runs evaluated before eval.parquet held kitchen rows), n_seeds. Empty when no run has a kitchen
    evaluation."""
    keys = _check_by(runs, by)
    rates = [f"rate_{t}" for t in KITCHEN_TASKS]
    schema = {"steps": pl.Int64, **{k: runs.runs.schema[k] for k in keys}, "tasks_mean": pl.Float64,
              "tasks_std": pl.Float64, "tasks_ci_low": pl.Float64, "tasks_ci_high": pl.Float64,
              "tasks_all_mean": pl.Float64, "tasks_all_std": pl.Float64, **dict.fromkeys(rates, pl.Float64),
              "n_seeds": pl.Int64}
    points = _kitchen_points(runs)
    if points.height == 0:
        return pl.DataFrame(schema=schema)
    done = [f"done_{t}" for t in KITCHEN_TASKS]
    if steps is None:
        values = points.group_by(RUN_KEY).agg(pl.all().exclude(RUN_KEY).sort_by("env_steps").last()).with_columns(
            pl.lit(None, dtype=pl.Int64).alias("steps"))
    else:
        grid_steps = _steps_grid(steps)
        grid = runs.runs.select(RUN_KEY).join(grid_steps, how="cross")
        at = _values_at(points.select(RUN_KEY, "env_steps", "cover"), grid, runs)
        values = at.join(points.select(RUN_KEY, pl.col("env_steps").alias("eval_steps"), "all", *done),
                         on=[RUN_KEY, "eval_steps"], how="left")
    values = _with_keys(values, runs, keys)
    stats = _summary(values, ["steps", *keys], {"tasks": "cover", "tasks_all": "all"})
    intervals = _mean_intervals(values, ["steps", *keys]).rename({"ci_low": "tasks_ci_low", "ci_high": "tasks_ci_high"})
    task_rates = values.group_by(["steps", *keys]).agg(
        pl.col(d).mean().alias(r) for d, r in zip(done, rates, strict=True))
    stats = stats.join(intervals, on=["steps", *keys], how="left", nulls_equal=True)
    stats = stats.join(task_rates, on=["steps", *keys], how="left", nulls_equal=True)
    return stats.select(list(schema)).cast(schema)  # type: ignore[arg-type]


def _kitchen_points(runs: Runs) -> pl.DataFrame:
    """(run, env_steps, cover = METRA's six tasks completed, all = of seven) at every kitchen evaluation.

    From eval.parquet's kitchen rows where a run has them (a task counts when any trajectory of the evaluation
    completed it; `rsd eval` writes these rows, and so does training's evaluation), else from the metrics'
    columns (runs written before eval.parquet held kitchen rows).
    """
    done_columns = {f"done_{t}": pl.Float64 for t in KITCHEN_TASKS}
    schema = {RUN_KEY: runs.runs.schema[RUN_KEY], "env_steps": pl.Int64, "cover": pl.Float64, "all": pl.Float64,
              **done_columns}
    parts = []
    ev = runs.evals
    if "kitchen_tasks" in ev.columns and ev.height:
        rows = ev.filter(pl.col("task") == "kitchen").select(RUN_KEY, "env_steps", "kitchen_tasks")
        done = rows.group_by(RUN_KEY, "env_steps").agg(pl.col("kitchen_tasks").explode().drop_nulls().unique())
        parts.append(done.select(
            RUN_KEY, pl.col("env_steps").cast(pl.Int64),
            pl.col("kitchen_tasks").list.eval(pl.element().is_in(list(KITCHEN_SCORED_TASKS))).list.sum()
            .cast(pl.Float64).alias("cover"),
            pl.col("kitchen_tasks").list.len().cast(pl.Float64).alias("all"),
            *(pl.col("kitchen_tasks").list.contains(t).cast(pl.Float64).alias(f"done_{t}") for t in KITCHEN_TASKS)))
    if all(c in runs.metrics.columns for c in KITCHEN_COLUMNS):
        parts.append(runs.metrics.select(
            RUN_KEY, "env_steps", pl.col("eval_kitchen_tasks").cast(pl.Float64).alias("cover"),
            pl.col("eval_kitchen_tasks_all").cast(pl.Float64).alias("all"),
            *(pl.lit(None, dtype=pl.Float64).alias(c) for c in done_columns)).filter(pl.col("cover").is_not_null()))
    if not parts:
        return pl.DataFrame(schema=schema)
    points = pl.concat([p.cast(schema) for p in parts])  # type: ignore[arg-type]
    return points.unique([RUN_KEY, "env_steps"], keep="first", maintain_order=True).sort(RUN_KEY, "env_steps")


def _steps_grid(steps: Iterable[int | float]) -> pl.DataFrame:
    """The distinct env-step counts asked for, sorted, as a one-column ``steps`` frame."""
    return pl.DataFrame({"steps": sorted({_as_steps(s) for s in steps})}, schema={"steps": pl.Int64})


def _as_steps(value: int | float) -> int:
    """A step count given as an int or a whole float (1e6)."""
    if isinstance(value, bool) or not float(value).is_integer() or value < 0:
        raise AnalysisError(f"env steps must be a whole number >= 0; got {value!r}")
    return int(value)


# ---------------------------------------------------------------- eval.parquet tables


def _latest(frame: pl.DataFrame, keys: Sequence[str]) -> pl.DataFrame:
    """The rows of the latest evaluated epoch per ``keys`` (always including the run)."""
    return frame.filter(pl.col("epoch") == pl.col("epoch").max().over([RUN_KEY, *keys]))


def _goal_rows(runs: Runs) -> pl.DataFrame:
    ev = runs.evals
    if "final_distance" not in ev.columns or "success" not in ev.columns:
        return pl.DataFrame()
    rule = pl.col("success_rule") if "success_rule" in ev.columns else pl.lit(None, dtype=pl.String)
    return ev.filter(pl.col("task") == "goal").select(
        RUN_KEY, "epoch", "env_steps", "protocol", rule.cast(pl.String).alias("success_rule"),
        pl.col("final_distance").cast(pl.Float64), pl.col("success").cast(pl.Float64),
    )


def _zero_shot_points(runs: Runs) -> pl.DataFrame:
    """Per run, protocol, success rule and evaluated env steps: fd (mean final distance), ar (mean success), goals."""
    rows = _goal_rows(runs)
    if rows.height == 0:
        return rows
    return rows.group_by(RUN_KEY, "protocol", "success_rule", "env_steps").agg(
        pl.col("final_distance").mean().alias("fd"), pl.col("success").mean().alias("ar"), pl.len().alias("goals"),
    ).sort(RUN_KEY, "protocol", "success_rule", "env_steps")


def _zero_shot_at(runs: Runs, grid_steps: pl.DataFrame) -> pl.DataFrame:
    """Per run, (protocol, success_rule) it was evaluated under, and N of ``grid_steps``: the last zero-shot
    evaluation at or before N (eval_steps, fd, ar, goals), for runs trained to at least N env steps."""
    points = _zero_shot_points(runs)
    schema = {RUN_KEY: pl.String, "steps": pl.Int64, "protocol": pl.String, "success_rule": pl.String,
              "eval_steps": pl.Int64, "fd": pl.Float64, "ar": pl.Float64, "goals": pl.UInt32}
    if points.height == 0:
        return pl.DataFrame(schema=schema)
    grid = points.select(RUN_KEY, "protocol", "success_rule").unique().join(grid_steps, how="cross")
    return _values_at(points, grid, runs, values=("fd", "ar", "goals"), within=("protocol", "success_rule"))


def zero_shot_table(runs: Runs, by: Sequence[str] = ("env", "method"),
                    steps: Iterable[int | float] | None = None) -> pl.DataFrame:
    """Zero-shot goal reaching (Table 1) from eval.parquet: steps, by…, protocol, success_rule, fd_mean, fd_std,
    ar_mean, ar_std, ar_ci_low, ar_ci_high, n_seeds, goals, eval_steps_min, eval_steps_max.

    Per run the latest evaluated epoch of each (protocol, success_rule) — with ``steps``, at each N the last one at
    or before N, for runs trained to at least N (as :func:`cover_at_steps`; ``steps`` is null without) —; FD = mean
    final_distance and AR = mean success over its goals (``goals`` = the mean number of goals per run); then mean
    and sample std (ddof=1; null for one run) over runs, and AR's 95 % bootstrap interval of the mean (null below
    2 runs). Empty when no run has zero-shot rows.
    """
    keys = _check_by(runs, by)
    if steps is None:
        points = _zero_shot_points(runs)
        if points.height == 0:
            return pl.DataFrame()
        per_run = points.filter(pl.col("env_steps") == pl.col("env_steps").max().over(
            RUN_KEY, "protocol", "success_rule")).rename({"env_steps": "eval_steps"}).with_columns(
            pl.lit(None, dtype=pl.Int64).alias("steps"))
    else:
        grid_steps = _steps_grid(steps)
        per_run = _zero_shot_at(runs, grid_steps)
        if per_run.height == 0:
            return pl.DataFrame()
    per_run = _with_keys(per_run, runs, keys)
    group = ["steps", *keys, "protocol", "success_rule"]
    extra = per_run.group_by(group).agg(pl.col("goals").mean(), *_eval_range())
    intervals = _mean_intervals(per_run, group, "ar").rename({"ci_low": "ar_ci_low", "ci_high": "ar_ci_high"})
    stats = _summary(per_run, group, {"fd": "fd", "ar": "ar"}).join(intervals, on=group, how="left", nulls_equal=True)
    stats = stats.join(extra, on=group, how="left", nulls_equal=True)
    columns = [*group, "fd_mean", "fd_std", "ar_mean", "ar_std", "ar_ci_low", "ar_ci_high", "n_seeds", "goals",
               "eval_steps_min", "eval_steps_max"]
    return stats.select(columns).sort(group, nulls_last=True)


def eval_cover_table(runs: Runs, by: Sequence[str] = ("env", "method")) -> pl.DataFrame:
    """CoverCoords from eval.parquet (the periodic evaluation and `rsd eval`): by…, protocol, mean, std,
    n_seeds, trajectories, eval_steps_min, eval_steps_max.

    One evaluation's CoverCoords = the number of distinct (cell_x, cell_y) pairs over its rows; per run the
    latest evaluated epoch of each protocol; then mean and sample std over runs. Empty without cover rows.
    """
    keys = _check_by(runs, by)
    ev = runs.evals
    if ev.height == 0 or "cell_x" not in ev.columns or "cell_y" not in ev.columns:
        return pl.DataFrame()
    rows = _latest(ev.filter(pl.col("task") == "cover"), ["protocol"])
    if rows.height == 0:
        return pl.DataFrame()
    trajectories = rows.group_by(RUN_KEY, "protocol").agg(pl.len().alias("trajectories"))
    cells = (
        rows.select(RUN_KEY, "protocol", "env_steps", "cell_x", "cell_y")
        .explode(["cell_x", "cell_y"])
        .drop_nulls(["cell_x", "cell_y"])
        # One integer per cell (|cell_y| < 2^31 always holds), much faster to count than (x, y) structs.
        .select(RUN_KEY, "protocol", (pl.col("cell_x").cast(pl.Int64) * 2**32 + pl.col("cell_y")).alias("cell"))
    )
    per_run = (
        rows.group_by(RUN_KEY, "protocol")
        .agg(pl.col("env_steps").max().alias("eval_steps"))
        .join(cells.group_by(RUN_KEY, "protocol").agg(pl.col("cell").n_unique().alias("cover")),
              on=[RUN_KEY, "protocol"], how="left")
        .with_columns(pl.col("cover").fill_null(0).cast(pl.Float64))
        .join(trajectories, on=[RUN_KEY, "protocol"])
    )
    per_run = _with_keys(per_run, runs, keys)
    group = [*keys, "protocol"]
    extra = per_run.group_by(group).agg(pl.col("trajectories").mean(), *_eval_range())
    return _summary(per_run, group, {"": "cover"}).join(extra, on=group, how="left", nulls_equal=True).sort(
        group, nulls_last=True
    )


def runs_overview(runs: Runs, protocol: str = "authors") -> pl.DataFrame:
    """One row per run: run, env, method, seed, preset, epochs, last_env_steps, total_env_steps, complete,
    has_eval, last_cover (the latest periodic CoverCoords, null before the first evaluation)."""
    last = cover_points(runs, protocol).group_by(RUN_KEY).agg(
        pl.col("cover").sort_by("env_steps").last().alias("last_cover")
    )
    cols = [RUN_KEY, "run", "env", "method", "seed", "preset", "epochs", "last_env_steps", "total_env_steps",
            "complete", "has_eval"]
    table = runs.runs.select([c for c in cols if c in runs.runs.columns])
    return table.join(last, on=RUN_KEY, how="left").sort("env", "method", "seed", "run", nulls_last=True)


