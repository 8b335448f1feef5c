"""Finding run folders and loading their config, metrics and evaluations into polars frames (:class:`Runs`)."""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl
import polars.selectors as cs

from rsd.config import LEGACY_VALUES
from rsd.storage.results import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    COVER_PROTOCOLS,
    EVAL_FILE,
    METRICS_FILE,
    PICTURES_DIR,
    cover_column,
)
from rsd.storage.runfiles import RunFileError, read_json, verify
from rsd.storage.runlog import epochs_from_one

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

# A folder name as `rsd.storage.runlog.run_name` makes it: {env}__{method}__{seed}__{YYYYmmdd-HHMMSS}[-k].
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
    """A folder that is (or was meant to be) a run folder, so a missing config.json is worth a warning.

    OSError (a folder this user may not read) propagates: the callers skip that folder with its reason.
    """
    return (
        (folder / CONFIG_FILE).is_file()
        or (folder / METRICS_FILE).is_file()
        or (folder / CHECKPOINT_DIR).is_dir()
        or bool(_RUN_NAME.match(folder.name))
    )


def _os_reason(error: OSError) -> str:
    return (error.strerror or str(error)).lower()


def _runs_below(folder: Path, skipped: list[Skipped]) -> list[Path]:
    """Run folders inside ``folder`` at any depth, without descending into run folders, hidden folders or other
    file systems (``rsd analyze /`` stays out of /proc); folders that cannot be read go into ``skipped``."""
    found: list[Path] = []

    def unreadable(error: OSError) -> None:
        skipped.append(Skipped(str(error.filename or folder), f"cannot be read ({_os_reason(error)})"))

    try:
        device = folder.stat().st_dev
    except OSError as e:
        unreadable(e)
        return found
    for root, dirs, _files in os.walk(folder, onerror=unreadable):
        kept = []
        for d in sorted(d for d in dirs if not d.startswith(".") and d not in _RUN_SUBFOLDERS):
            child = Path(root) / d
            try:
                if child.is_symlink() or child.stat().st_dev != device:
                    continue
                if _looks_like_run(child):
                    found.append(child)
                    continue
            except OSError as e:
                unreadable(e)
                continue
            kept.append(d)
        dirs[:] = kept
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
            try:
                _find_in(path, add, skipped)
            except OSError as e:
                skipped.append(Skipped(str(path), f"cannot be read ({_os_reason(e)})"))
    return runs, skipped


def _find_in(path: Path, add: Any, skipped: list[Skipped]) -> None:
    """The run folders of one named path, given to ``add``; what is not one goes into ``skipped``."""
    if not path.exists():
        skipped.append(Skipped(str(path), "does not exist"))
    elif not path.is_dir():
        skipped.append(Skipped(str(path), "not a folder (give a run folder or a folder of run folders)"))
    elif _looks_like_run(path):
        add(path)
    elif below := _runs_below(path, skipped):
        for folder in below:
            add(folder)
    else:
        skipped.append(Skipped(str(path), f"no run folders in it (a run folder holds {CONFIG_FILE})"))


# ---------------------------------------------------------------- reading one run


def _short(error: BaseException) -> str:
    """The first line of an exception message, capped, for a one-line warning."""
    text = str(error).strip().splitlines()
    line = text[0] if text else type(error).__name__
    return line if len(line) <= 200 else line[:197] + "..."


def _read_config(folder: Path) -> dict[str, Any] | str:
    """The config object of config.json, or why it cannot be used.

    Read leniently on purpose (not through ``RunDir.open``): analysis needs only the identity fields, and
    runs written by other versions of rsd (fields added or removed) must stay comparable. A field added after
    the run was written reads as the value that reproduces what the run did (``rsd.config.LEGACY_VALUES``),
    so ``--by FIELD`` groups old and new runs alike.
    """
    file = folder / CONFIG_FILE
    try:
        present, metrics_present = file.is_file(), (folder / METRICS_FILE).is_file()
    except OSError as e:
        return f"cannot be read ({_os_reason(e)})"
    if not present:
        if metrics_present:
            return f"no {CONFIG_FILE} (metrics without a config cannot be grouped)"
        return f"no {CONFIG_FILE} yet (run being created?)"
    try:
        data = read_json(file)
    except RunFileError as e:
        return f"{CONFIG_FILE}: {_short(e).removeprefix(str(file) + ': ')}"
    config = data.get("config") if isinstance(data, dict) else None
    if not isinstance(config, dict):
        return f"{CONFIG_FILE}: no 'config' object"
    for key, kind in (("env", str), ("method", str), ("seed", int)):
        value = config.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            return f"{CONFIG_FILE}: config.{key} is missing or not a {kind.__name__}"
    # Which code made the run (config.json keeps it beside the config): `rsd analyze` warns when a group mixes codes.
    made_by = {k: data[k] for k in PROVENANCE_KEYS if isinstance(data.get(k), str)}
    return {**{k: v for k, v in LEGACY_VALUES.items() if k not in config}, **config, **made_by}


#: The fields of config.json (outside its config) that say which code made a run.
PROVENANCE_KEYS = ("rsd_version", "git_commit")


def _checksum_problem(file: Path) -> str | None:
    """Why ``file`` fails its checksum (``NAME.sha256``, see rsd.storage.runfiles), None when it passes or has none.

    Checked before polars reads the file: a damaged parquet file can hold wrong values that still parse.
    """
    try:
        verify(file)
    except RunFileError as e:
        return f"{file.name}: {_short(e).removeprefix(str(file) + ': ')}"
    except OSError as e:
        return f"{file.name}: cannot be read ({_os_reason(e)})"
    return None


#: The kitchen's tasks-completed columns of metrics.parquet (rsd.evaluation.kitchen), read with the CoverCoords ones.
KITCHEN_COLUMNS = ("eval_kitchen_tasks", "eval_kitchen_tasks_all")


def _evaluation_columns() -> list[str]:
    """The periodic evaluation's score columns: CoverCoords per protocol (and its legacy name), the kitchen's tasks."""
    return [*(cover_column(p) for p in COVER_PROTOCOLS), LEGACY_COVER_COLUMN, *KITCHEN_COLUMNS]


def _scan_metrics(file: Path, extra: Sequence[str] | None) -> pl.LazyFrame:
    """metrics.parquet with the core columns typed; one query, so a file costs one polars collect.

    ``extra`` None keeps every column, else only the core and CoverCoords columns plus ``extra`` (where present).
    """
    frame = pl.scan_parquet(file)
    if extra is not None:
        frame = frame.select(cs.by_name(*CORE_METRICS, *_evaluation_columns(), *extra, require_all=False))
    return frame.with_columns(
        epochs_from_one(), pl.col("env_steps").cast(pl.Int64),
        cs.by_name("wall_time", *_evaluation_columns(), require_all=False).cast(pl.Float64),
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
    for name in [*CORE_METRICS, *_evaluation_columns()]:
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


def _resumed_target(folder: Path) -> int | None:
    """The total env steps the newest checkpoint was trained towards: a resume with a longer --steps records it
    there (config.json is written once, with the first target)."""
    checkpoints = folder / CHECKPOINT_DIR
    try:
        names = sorted(p.name for p in checkpoints.iterdir() if p.name.startswith("epoch_"))
    except OSError:
        return None
    for name in reversed(names):
        try:
            total = read_json(checkpoints / name / "manifest.json").get("config", {}).get("total_env_steps")
        except (RunFileError, AttributeError):
            continue
        return total if isinstance(total, int) and not isinstance(total, bool) else None
    return None


def _run_row(ident: dict[str, Any], config: dict[str, Any], metrics: pl.DataFrame, has_eval: bool,
             folder: Path | None = None) -> dict[str, Any]:
    """The row of :attr:`Runs.runs` for one run: identity, scalar config fields, progress."""
    scalars = {k: v for k, v in config.items() if isinstance(v, (bool, int, float, str)) and k not in ident}
    last = metrics["env_steps"].max()
    total = config.get("total_env_steps")
    resumed = _resumed_target(folder) if folder is not None else None
    if isinstance(resumed, int) and (not isinstance(total, int) or resumed > total):
        total = scalars["total_env_steps"] = resumed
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
        rows.append(_run_row(_identity(folder, config), config, frame, isinstance(ev, pl.DataFrame), folder))
    table = _runs_table(rows)
    base = {n: t for n, t in _RUNS_SCHEMA.items() if n in (RUN_KEY, *IDENTITY_COLUMNS)}
    return Runs(
        runs=table,
        metrics=_stack(metrics, table, {**base, **CORE_METRICS}),
        evals=_stack(evals, table, {**base, "epoch": pl.Int64, "env_steps": pl.Int64, "task": pl.String,
                                    "protocol": pl.String}),
        skipped=skipped,
    )


