"""Tables and curves over many run folders, from their files alone (polars + numpy; no torch).

`rsd analyze` is a thin layer over this module. The run-folder files and their columns are the contract
of :mod:`rsd.results`; nothing here imports torch, so analysing hundreds of runs costs no GPU stack.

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

from __future__ import annotations

import glob
import json
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl
import polars.selectors as cs

from rsd.results import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    COVER_PROTOCOLS,
    EVAL_FILE,
    METRICS_FILE,
    PICTURES_DIR,
    cover_column,
)
from rsd.runfiles import RunFileError, verify
from rsd.stats import bootstrap_mean_ci, paired_test

#: Column naming the run in every frame of :class:`Runs` (the folder's path as found; unique per run).
RUN_KEY = "path"
#: Columns added to the metrics and eval frames from config.json.
IDENTITY_COLUMNS = ("run", "env", "method", "seed", "preset")
#: The CoverCoords column of metrics.parquet before the per-protocol names; read as the authors protocol.
LEGACY_COVER_COLUMN = "eval_cover_coords"
#: metrics.parquet columns analysis needs, with the type they are read as.
CORE_METRICS = {"epoch": pl.Int64, "env_steps": pl.Int64, "wall_time": pl.Float64}
#: Status columns of :attr:`Runs.runs` (besides path, run and the config fields).
STATUS_COLUMNS = ("epochs", "last_env_steps", "complete", "has_eval")
ALIGN_RULES = ("exact", "carry")

# A folder name as `rsd.runlog.run_name` makes it: {env}__{method}__{seed}__{YYYYmmdd-HHMMSS}[-k].
_RUN_NAME = re.compile(r"^.+__.+__\d+__\d{8}-\d{6}(-\d+)?$")
# Folders inside a run folder that never hold run folders (skipped while searching for runs).
_RUN_SUBFOLDERS = frozenset({CHECKPOINT_DIR, PICTURES_DIR, "tensorboard"})
_RUNS_SCHEMA = {
    RUN_KEY: pl.String, "run": pl.String, "env": pl.String, "method": pl.String, "seed": pl.Int64,
    "preset": pl.String, "total_env_steps": pl.Int64, "epochs": pl.Int64, "last_env_steps": pl.Int64,
    "complete": pl.Boolean, "has_eval": pl.Boolean,
}


class AnalysisError(ValueError):
    """A request the loaded runs cannot answer (unknown grouping key, protocol, …); the message says why."""


class Skipped(NamedTuple):
    """A run folder (or one of its files) left out, and why; ``str()`` is the warning line."""

    path: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


@dataclass(frozen=True)
class Runs:
    """The loaded run folders.

    ``runs``: one row per run: path, run (folder name), env, method, seed, preset, every other scalar
    config field, and epochs / last_env_steps / complete (reached total_env_steps) / has_eval.
    ``metrics``: the metrics.parquet rows of all runs, with path and run/env/method/seed/preset added.
    ``evals``: the eval.parquet rows of all runs, identity columns taken from config.json (empty if none).
    ``skipped``: what was left out, with the reason; runs with a bad eval.parquet keep their metrics.
    """

    runs: pl.DataFrame
    metrics: pl.DataFrame
    evals: pl.DataFrame
    skipped: list[Skipped] = field(default_factory=list)

    def __len__(self) -> int:
        return self.runs.height

    @property
    def has_evals(self) -> bool:
        return self.evals.height > 0


# ---------------------------------------------------------------- finding run folders


def _looks_like_run(folder: Path) -> bool:
    """A folder that is (or was meant to be) a run folder, so a missing config.json is worth a warning."""
    return (
        (folder / CONFIG_FILE).is_file()
        or (folder / METRICS_FILE).is_file()
        or (folder / CHECKPOINT_DIR).is_dir()
        or bool(_RUN_NAME.match(folder.name))
    )


def _runs_below(folder: Path) -> list[Path]:
    """Run folders inside ``folder`` at any depth, without descending into run folders or hidden folders."""
    found: list[Path] = []
    for root, dirs, _files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in _RUN_SUBFOLDERS)
        for d in list(dirs):
            child = Path(root) / d
            if _looks_like_run(child):
                found.append(child)
                dirs.remove(d)
    return found


def _expand(arg: str) -> tuple[list[Path], list[Skipped]]:
    """The paths one argument names: itself, or its glob matches (for patterns the shell did not expand)."""
    if not any(c in arg for c in "*?["):
        return [Path(arg)], []
    matches = sorted(glob.glob(arg, recursive=True))
    if not matches:
        return [], [Skipped(arg, "no file or folder matches this pattern")]
    return [Path(m) for m in matches], []


def find_runs(paths: Iterable[str | os.PathLike[str]]) -> tuple[list[Path], list[Skipped]]:
    """Run folders named by ``paths``: run folders, globs, or folders holding run folders (at any depth).

    Each folder appears once (by resolved path), in the order given. Paths that exist but hold no run
    folder, and patterns that match nothing, come back as :class:`Skipped`.
    """
    runs: list[Path] = []
    skipped: list[Skipped] = []
    seen: set[Path] = set()

    def add(folder: Path) -> None:
        real = folder.resolve()
        if real not in seen:
            seen.add(real)
            runs.append(folder)

    for arg in paths:
        expanded, missing = _expand(os.fspath(arg))
        skipped += missing
        for path in expanded:
            if not path.exists():
                skipped.append(Skipped(str(path), "does not exist"))
            elif not path.is_dir():
                skipped.append(Skipped(str(path), "not a folder (give a run folder or a folder of run folders)"))
            elif _looks_like_run(path):
                add(path)
            elif below := _runs_below(path):
                for folder in below:
                    add(folder)
            else:
                skipped.append(Skipped(str(path), f"no run folders in it (a run folder holds {CONFIG_FILE})"))
    return runs, skipped


# ---------------------------------------------------------------- reading one run


def _short(error: BaseException) -> str:
    """The first line of an exception message, capped, for a one-line warning."""
    text = str(error).strip().splitlines()
    line = text[0] if text else type(error).__name__
    return line if len(line) <= 200 else line[:197] + "..."


def _read_config(folder: Path) -> dict[str, Any] | str:
    """The config object of config.json, or why it cannot be used.

    Read leniently on purpose (not through ``RunDir.open``): analysis needs only the identity fields, and
    runs written by other versions of rsd (fields added or removed) must stay comparable.
    """
    file = folder / CONFIG_FILE
    if not file.is_file():
        if (folder / METRICS_FILE).is_file():
            return f"no {CONFIG_FILE} (metrics without a config cannot be grouped)"
        return f"no {CONFIG_FILE} yet (run being created?)"
    try:
        data = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        return f"{CONFIG_FILE}: unreadable ({_short(e)})"
    config = data.get("config") if isinstance(data, dict) else None
    if not isinstance(config, dict):
        return f"{CONFIG_FILE}: no 'config' object"
    for key, kind in (("env", str), ("method", str), ("seed", int)):
        value = config.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            return f"{CONFIG_FILE}: config.{key} is missing or not a {kind.__name__}"
    return config


def _checksum_problem(file: Path) -> str | None:
    """Why ``file`` fails its checksum (``NAME.sha256``, see rsd.runfiles), None when it passes or has none.

    Checked before polars reads the file: a damaged parquet file can hold wrong values that still parse.
    """
    try:
        verify(file)
    except RunFileError as e:
        return f"{file.name}: {_short(e).removeprefix(str(file) + ': ')}"
    return None


def _cover_columns() -> list[str]:
    return [*(cover_column(p) for p in COVER_PROTOCOLS), LEGACY_COVER_COLUMN]


def _scan_metrics(file: Path, extra: Sequence[str] | None) -> pl.LazyFrame:
    """metrics.parquet with the core columns typed; one query, so a file costs one polars collect.

    ``extra`` None keeps every column, else only the core and CoverCoords columns plus ``extra`` (where present).
    """
    frame = pl.scan_parquet(file)
    if extra is not None:
        frame = frame.select(cs.by_name(*CORE_METRICS, *_cover_columns(), *extra, require_all=False))
    return frame.with_columns(
        pl.col("epoch").cast(pl.Int64), pl.col("env_steps").cast(pl.Int64),
        cs.by_name("wall_time", *_cover_columns(), require_all=False).cast(pl.Float64),
    )


def _metrics_problem(file: Path, error: Exception) -> str:
    """Why :func:`_scan_metrics` failed, naming the column where one is at fault (the rare, slow path)."""
    try:
        schema = pl.read_parquet_schema(file)
    except Exception as e:  # polars raises several error types for a damaged file
        return f"{METRICS_FILE}: unreadable ({_short(e)})"
    for name in ("epoch", "env_steps"):
        if name not in schema:
            return f"{METRICS_FILE}: no {name!r} column"
    for name in [*CORE_METRICS, *_cover_columns()]:
        if name in schema and not (schema[name].is_numeric() or schema[name] == pl.Null):
            return f"{METRICS_FILE}: column {name!r} is not numeric ({schema[name]})"
    return f"{METRICS_FILE}: unreadable ({_short(error)})"


def _collect_each(queries: list[pl.LazyFrame]) -> list[pl.DataFrame | Exception]:
    """Collect ``queries`` in parallel (one polars call); should one fail, collect them one by one, so a
    broken file costs only its own run."""
    try:
        return list(pl.collect_all(queries))
    except Exception:
        results: list[pl.DataFrame | Exception] = []
        for query in queries:
            try:
                results.append(query.collect())
            except Exception as e:  # a damaged file, a missing or non-numeric column
                results.append(e)
        return results


def _read_metrics_many(folders: list[Path], extra: Sequence[str] | None) -> list[pl.DataFrame | str]:
    """metrics.parquet of each folder with the core columns typed, or why it cannot be used."""
    results: list[pl.DataFrame | str] = []
    queries: dict[int, pl.LazyFrame] = {}
    for i, folder in enumerate(folders):
        file = folder / METRICS_FILE
        results.append(f"no {METRICS_FILE} yet (run in progress? the trainer writes it at each checkpoint)")
        if (problem := _checksum_problem(file)) is not None:
            results[i] = problem
        elif file.is_file():
            try:
                queries[i] = _scan_metrics(file, extra)
            except Exception as e:
                results[i] = _metrics_problem(file, e)
    for i, frame in zip(queries, _collect_each(list(queries.values()))):
        if isinstance(frame, Exception):
            results[i] = _metrics_problem(folders[i] / METRICS_FILE, frame)
        elif frame.height == 0:
            results[i] = f"{METRICS_FILE}: no epochs logged yet (run in progress?)"
        else:
            results[i] = frame
    return results


_EVAL_REQUIRED = ("epoch", "env_steps", "task", "protocol")


def _read_evals_many(folders: list[Path]) -> list[pl.DataFrame | Skipped | None]:
    """eval.parquet of each folder: a frame, None when the run has none, or a Skipped naming the file."""
    results: list[pl.DataFrame | Skipped | None] = [None] * len(folders)
    queries: dict[int, pl.LazyFrame] = {}
    for i, folder in enumerate(folders):
        if (problem := _checksum_problem(folder / EVAL_FILE)) is not None:
            results[i] = Skipped(str(folder / EVAL_FILE), f"{problem}; this run's eval.parquet tables leave it out")
        elif (folder / EVAL_FILE).is_file():
            queries[i] = pl.scan_parquet(folder / EVAL_FILE)
    for i, frame in zip(queries, _collect_each(list(queries.values()))):
        file = str(folders[i] / EVAL_FILE)
        if isinstance(frame, Exception):
            results[i] = Skipped(file, f"unreadable ({_short(frame)}); this run's eval.parquet tables leave it out")
        elif missing := [c for c in _EVAL_REQUIRED if c not in frame.columns]:
            results[i] = Skipped(file, f"no {', '.join(map(repr, missing))} column; this run's eval.parquet "
                                       "is left out")
        else:
            results[i] = frame
    return results


def _identity(folder: Path, config: dict[str, Any]) -> dict[str, Any]:
    preset = config.get("preset")
    return {
        RUN_KEY: str(folder), "run": folder.name, "env": config["env"], "method": config["method"],
        "seed": config["seed"], "preset": preset if isinstance(preset, str) else None,
    }


def _run_row(ident: dict[str, Any], config: dict[str, Any], metrics: pl.DataFrame, has_eval: bool) -> dict[str, Any]:
    """The row of :attr:`Runs.runs` for one run: identity, scalar config fields, progress."""
    scalars = {k: v for k, v in config.items() if isinstance(v, (bool, int, float, str)) and k not in ident}
    last = metrics["env_steps"].max()
    total = config.get("total_env_steps")
    return {
        **ident, **scalars, "epochs": metrics.height, "last_env_steps": last,
        "complete": isinstance(total, int) and isinstance(last, int) and last >= total, "has_eval": has_eval,
    }


# ---------------------------------------------------------------- loading many runs


def _stack(parts: list[tuple[int, pl.DataFrame]], table: pl.DataFrame, schema: dict[str, Any]) -> pl.DataFrame:
    """The frames of ``parts`` ((row of the run in ``table``, frame)) stacked, identity columns first.

    Frames with different columns stack with nulls (int/float widened). The identity columns are gathered
    from ``table`` once for all rows rather than added per file, which keeps 300 runs fast; columns of the
    same names inside the files (eval.parquet has run/env/method/seed) are replaced by config.json's.
    """
    if not parts:
        return pl.DataFrame(schema=schema)
    body = pl.concat([frame for _, frame in parts], how="diagonal_relaxed")
    index = pl.Series(np.repeat([i for i, _ in parts], [frame.height for _, frame in parts]), dtype=pl.UInt32)
    identity = table.select(RUN_KEY, *IDENTITY_COLUMNS)[index]
    return pl.concat([identity, body.drop(identity.columns, strict=False)], how="horizontal")


def _runs_table(rows: list[dict[str, Any]]) -> pl.DataFrame:
    """:attr:`Runs.runs` from one dict per run (config fields of other rsd versions may be missing: null)."""
    if not rows:
        return pl.DataFrame(schema=_RUNS_SCHEMA)
    table = pl.from_dicts(rows, infer_schema_length=None, strict=False)
    return table.with_columns([pl.col(n).cast(t) for n, t in _RUNS_SCHEMA.items() if n in table.columns])


def load_runs(paths: Iterable[str | os.PathLike[str]], *, columns: Sequence[str] | None = None) -> Runs:
    """Load the run folders named by ``paths`` (see :func:`find_runs`) into one :class:`Runs`.

    Runs still in progress load with the epochs they have; folders without a usable config.json or
    metrics.parquet are left out with the reason in :attr:`Runs.skipped`. ``columns``: metrics columns to
    load besides epoch, env_steps, wall_time and the CoverCoords columns (None loads every column; fewer
    columns load faster).
    """
    folders, skipped = find_runs(paths)
    configs: list[tuple[Path, dict[str, Any]]] = []
    for folder in folders:
        config = _read_config(folder)
        if isinstance(config, str):
            skipped.append(Skipped(str(folder), config))
        else:
            configs.append((folder, config))
    usable: list[tuple[Path, dict[str, Any], pl.DataFrame]] = []
    for (folder, config), frame in zip(configs, _read_metrics_many([f for f, _ in configs], columns)):
        if isinstance(frame, str):
            skipped.append(Skipped(str(folder), frame))
        else:
            usable.append((folder, config, frame))
    rows: list[dict[str, Any]] = []
    metrics: list[tuple[int, pl.DataFrame]] = []
    evals: list[tuple[int, pl.DataFrame]] = []
    for i, ((folder, config, frame), ev) in enumerate(zip(usable, _read_evals_many([f for f, _, _ in usable]))):
        if isinstance(ev, Skipped):
            skipped.append(ev)
        elif ev is not None:
            evals.append((i, ev))
        metrics.append((i, frame))
        rows.append(_run_row(_identity(folder, config), config, frame, isinstance(ev, pl.DataFrame)))
    table = _runs_table(rows)
    base = {n: t for n, t in _RUNS_SCHEMA.items() if n in (RUN_KEY, *IDENTITY_COLUMNS)}
    return Runs(
        runs=table,
        metrics=_stack(metrics, table, {**base, **CORE_METRICS}),
        evals=_stack(evals, table, {**base, "epoch": pl.Int64, "env_steps": pl.Int64, "task": pl.String,
                                    "protocol": pl.String}),
        skipped=skipped,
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


def _values_at(points: pl.DataFrame, grid: pl.DataFrame, runs: Runs) -> pl.DataFrame:
    """For each (path, steps) of ``grid``: the last evaluation at or before ``steps`` (columns eval_steps,
    cover), for runs that have trained to at least ``steps`` env steps; other grid rows are dropped."""
    reached = runs.runs.select(RUN_KEY, "last_env_steps")
    left = (
        grid.join(reached, on=RUN_KEY)
        .filter(pl.col("steps") <= pl.col("last_env_steps"))
        .drop("last_env_steps")
        .sort("steps")
    )
    right = points.select(RUN_KEY, pl.col("env_steps").alias("eval_steps"), "cover").sort("eval_steps")
    # Both sides are sorted on the step column globally, hence within every run (polars cannot check that).
    joined = left.join_asof(right, left_on="steps", right_on="eval_steps", by=RUN_KEY, strategy="backward",
                            check_sortedness=False)
    return joined.filter(pl.col("cover").is_not_null())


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
    grid_steps = pl.DataFrame({"steps": sorted({_as_steps(s) for s in steps})}, schema={"steps": pl.Int64})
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


def paired_at_steps(runs: Runs, steps: Iterable[int | float], by: Sequence[str] = ("env", "method"),
                    protocol: str = "authors") -> pl.DataFrame:
    """Every two groups of ``by`` compared seed by seed at each N env steps (CoverCoords, as in
    :func:`cover_at_steps`): steps, env, a, b, n_pairs, mean_diff (a − b), ci_low, ci_high, p_value, wins,
    losses.

    Groups are compared within one env (when env is a key); a seed counts when both groups have a run of
    it that reached N steps (a group with two runs of one seed is refused). mean_diff's interval is the
    95 % bootstrap of the mean difference; p_value is the exact paired sign-flip permutation test
    (:func:`rsd.stats.paired_test`). Pairs with no common seed are left out.
    """
    keys = _check_by(runs, by)
    if "seed" in keys:
        raise AnalysisError("a paired comparison pairs runs by seed: leave seed out of --by")
    grid_steps = pl.DataFrame({"steps": sorted({_as_steps(s) for s in steps})}, schema={"steps": pl.Int64})
    grid = runs.runs.select(RUN_KEY).join(grid_steps, how="cross")
    values = _values_at(cover_points(runs, protocol), grid, runs)
    values = values.join(runs.runs.select(RUN_KEY, "seed", *keys), on=RUN_KEY, how="inner")
    twice = values.group_by(["steps", *keys, "seed"]).len().filter(pl.col("len") > 1)
    if twice.height:
        row = twice.row(0, named=True)
        raise AnalysisError(
            f"group {_group_label(row, keys)!r} has {row['len']} runs of seed {row['seed']}: a paired comparison "
            "needs one run per seed (split them with --by, e.g. --by env,method,<the field that differs>)"
        )
    within = [k for k in keys if k == "env"]
    labels = [k for k in keys if k != "env"] or keys
    rows: list[dict[str, Any]] = []
    for (n_steps, *env), part in values.group_by(["steps", *within], maintain_order=True):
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
                rows.append({"steps": n_steps, "env": env[0] if env else None, "a": a, "b": b, **test._asdict()})
    schema = {"steps": pl.Int64, "env": pl.String, "a": pl.String, "b": pl.String, "n_pairs": pl.Int64,
              "mean_diff": pl.Float64, "ci_low": pl.Float64, "ci_high": pl.Float64, "p_value": pl.Float64,
              "wins": pl.Int64, "losses": pl.Int64}
    table = pl.DataFrame(rows, schema=schema)
    return table.with_columns(pl.col("ci_low").fill_nan(None), pl.col("ci_high").fill_nan(None)).sort(
        "steps", "env", "a", "b", nulls_last=True)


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


def zero_shot_table(runs: Runs, by: Sequence[str] = ("env", "method")) -> pl.DataFrame:
    """Zero-shot goal reaching (Table 1) from eval.parquet: by…, protocol, success_rule, fd_mean, fd_std,
    ar_mean, ar_std, n_seeds, goals, eval_steps_min, eval_steps_max.

    Per run the latest evaluated epoch of each (protocol, success_rule); FD = mean final_distance and
    AR = mean success over its goals (``goals`` = the mean number of goals per run); then mean and sample
    std (ddof=1; null for one run) over runs. Empty when no run has zero-shot rows.
    """
    keys = _check_by(runs, by)
    rows = _goal_rows(runs)
    if rows.height == 0:
        return pl.DataFrame()
    per_run = _latest(rows, ["protocol", "success_rule"]).group_by(
        RUN_KEY, "protocol", "success_rule"
    ).agg(
        pl.col("final_distance").mean().alias("fd"), pl.col("success").mean().alias("ar"),
        pl.len().alias("goals"), pl.col("env_steps").max().alias("eval_steps"),
    )
    per_run = _with_keys(per_run, runs, keys)
    group = [*keys, "protocol", "success_rule"]
    extra = per_run.group_by(group).agg(pl.col("goals").mean(), *_eval_range())
    stats = _summary(per_run, group, {"fd": "fd", "ar": "ar"}).join(extra, on=group, how="left", nulls_equal=True)
    return stats.sort(group, nulls_last=True)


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


# ---------------------------------------------------------------- plot


def plot_coverage(curves: pl.DataFrame, out: str | os.PathLike[str], by: Sequence[str] = ("env", "method"),
                  title: str = "CoverCoords") -> Path:
    """Draw ``coverage_curves`` output to ``out`` (format from its suffix): one panel per env (when env is a
    grouping key), one line per remaining group with a shaded ±std band. Returns the path written.

    Uses matplotlib's Agg canvas directly (no pyplot), so no global backend is changed and no display is needed.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    keys = list(by)
    line_keys = [k for k in keys if k != "env"] or keys
    panels = curves["env"].unique().sort().to_list() if "env" in keys and curves.height else [None]
    ncols = min(len(panels), 3)
    nrows = -(-len(panels) // ncols)
    fig = Figure(figsize=(5.2 * ncols, 3.9 * nrows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    labels = curves.select(line_keys).unique().sort(line_keys, nulls_last=True).rows() if curves.height else []
    palette = [f"C{i % 10}" for i in range(len(labels))]
    colors = dict(zip(labels, palette))
    for i, env in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        part = curves if env is None else curves.filter(pl.col("env") == env)
        _draw_panel(ax, part, line_keys, colors)
        ax.set_title(str(env) if env is not None else "all runs")
        ax.set_xlabel("env steps")
        ax.set_ylabel("CoverCoords")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    path = Path(out)
    fig.savefig(path, dpi=130)
    return path


def _draw_panel(ax: Any, part: pl.DataFrame, line_keys: list[str], colors: dict[tuple[Any, ...], str]) -> None:
    """One panel: mean line (markers when sparse) and ±std band per group; a note when there is no data."""
    if part.height == 0:
        ax.text(0.5, 0.5, "no CoverCoords evaluations yet", ha="center", va="center", transform=ax.transAxes)
        return
    for key, group in part.sort("env_steps").group_by(line_keys, maintain_order=True):
        label_key = tuple(key)
        x = group["env_steps"].to_numpy()
        mean = group["mean"].to_numpy()
        std = group["std"].fill_null(0.0).to_numpy()
        most = group["n_seeds"].max()
        n = int(most) if isinstance(most, (int, float)) else 0
        color = colors.get(label_key, "C0")
        label = " / ".join(str(v) for v in label_key) + f" (n={n})"
        ax.plot(x, mean, color=color, label=label, marker="o" if len(x) <= 30 else None, markersize=3)
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
    ax.legend(fontsize="small")
