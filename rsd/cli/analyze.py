"""`rsd analyze`: tables and coverage curves over many run folders (rsd.analysis; polars, no torch).

Tables go to stdout in the chosen format; warnings (skipped folders), notes (tables left out) and the
summary line go to stderr, so ``--format csv > out.csv`` stays clean. polars and matplotlib are imported
inside :func:`run`, so building the `rsd` parser stays fast.
"""

from __future__ import annotations

import argparse
import difflib
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rsd import config as config_mod
from rsd.cli._parsers import add_command
from rsd.storage.results import COVER_PROTOCOLS, EVAL_FILE, KITCHEN_TASKS

if TYPE_CHECKING:
    import polars as pl

    from rsd.analysis import Runs

EXIT_USAGE = 2
#: The largest --at-steps value (every env-step count of a run is below it).
MAX_AT_STEPS = 2**53
FORMATS = ("table", "csv", "markdown")
#: The tables `--table` can pick. By default: cover, kitchen (for kitchen runs) and zero-shot (eval-cover mostly repeats the cover table:
#: the periodic evaluation writes both; it differs after `rsd eval` re-evaluations or for the metra protocol).
TABLES = ("cover", "paired", "kitchen", "zero-shot", "eval-cover", "curves", "runs")
DEFAULT_TABLES = ("cover", "kitchen", "zero-shot")
#: Same values as rsd.analysis.ALIGN_RULES (kept here so that building the parser does not import polars).
ALIGN_RULES = ("exact", "carry")
DEFAULT_BY = ("env", "method")

DESCRIPTION = """\
Tables and CoverCoords curves over any number of run folders (a folder holding run folders counts as all
of them; globs are expanded). Runs still in progress are included with the epochs they have; broken ones
are skipped with a warning. Statistics: mean ± sample std (ddof=1) over the runs (seeds) of a group; the
std is left out for a single run; n = runs that contributed. See docs/analysis.md.

eval.parquet is written by the periodic evaluation of `rsd train` and by `rsd eval`.

tables (--table):
  cover       CoverCoords of the periodic evaluation (metrics.parquet): the last evaluation of each run,
              or with --at-steps the last evaluation at or before each N, counting runs trained to >= N;
              with the 95 % bootstrap interval of the mean
  paired      with --at-steps: every two groups compared seed by seed (same env): mean difference a - b,
              its 95 % bootstrap interval, the exact paired sign-flip test's p, seeds won / lost
  kitchen     the appendix's kitchen table: tasks completed (of METRA's six; of all seven) and each task's
              rate over seeds at each --at-steps N, or at each run's last evaluation; with --at-steps also
              every two groups compared seed by seed (mean difference, interval, p); shown when runs have
              kitchen evaluations
  zero-shot   Table 1: FD (mean final distance) and AR (mean success, with its 95 % bootstrap interval)
              per protocol and success rule, from the latest evaluation in each run's eval.parquet, or
              with --at-steps the last one at or before each N; with paired and --at-steps also AR
              compared seed by seed (each group with its protocol, e.g. rsd against metra-d)
  eval-cover  CoverCoords from eval.parquet: distinct (cell_x, cell_y) per evaluation, latest per run
  curves      the coverage curve data (what --plot draws): CoverCoords per env steps
  runs        one line per run: progress, latest CoverCoords, whether it has eval.parquet
"""

EXAMPLES = """\
examples:
  rsd analyze runs/                                   # every run folder below runs/
  rsd analyze 'runs/pointmaze-large__*' --at-steps 1e6 2e6 --format markdown
  rsd analyze runs/ --by env,method,kl_mode --plot coverage.png
  rsd analyze runs/ --at-steps 576000 --table cover,paired   # RSD vs METRA, paired by seed
  rsd analyze runs/ --table curves --format csv > curves.csv

Give RUN_DIR… before --at-steps (which takes several values).
"""


# ---------------------------------------------------------------- argument types


def by_keys() -> list[str]:
    """Valid --by keys: the run (folder name) and every config field."""
    return ["run", *config_mod.FIELD_NAMES]


def parse_by(text: str) -> tuple[str, ...]:
    """``env,method`` → ("env", "method"); unknown keys are refused with a suggestion."""
    keys = tuple(k.strip() for k in text.split(",") if k.strip())
    if not keys:
        raise argparse.ArgumentTypeError("give at least one key, e.g. env,method")
    valid = by_keys()
    for key in keys:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f"; did you mean {close[0]}?" if close else "; valid: run, env, method, seed or a config field"
            raise argparse.ArgumentTypeError(f"unknown key {key!r}{hint}")
    return keys


def parse_steps(text: str) -> list[int]:
    """``1e6`` / ``1000000`` / ``1_000_000`` / ``1e6,2e6`` → whole env-step counts."""
    steps = []
    for item in (s.strip() for s in text.split(",")):
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid env steps {item!r} (a number like 1e6; give RUN_DIR… before --at-steps)"
            ) from None
        if not math.isfinite(value) or value < 0 or not value.is_integer():
            raise argparse.ArgumentTypeError(f"invalid env steps {item!r}: a whole number >= 0")
        if value > MAX_AT_STEPS:  # polars counts steps in 64-bit integers
            raise argparse.ArgumentTypeError(f"invalid env steps {item!r}: at most 2**53 = {MAX_AT_STEPS}")
        steps.append(int(value))
    return steps


def parse_tables(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    for name in names:
        if name not in TABLES:
            raise argparse.ArgumentTypeError(f"unknown table {name!r}; valid: {', '.join(TABLES)}")
    return names


def add_parser(sub: Any) -> None:
    p = add_command(sub, "analyze", help="tables and curves over many run folders", description=DESCRIPTION,
                    epilog=EXAMPLES)
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders, folders of run folders, or globs")
    p.add_argument("--by", type=parse_by, default=DEFAULT_BY, metavar="KEYS",
                   help="comma-separated grouping keys: env, method, preset, seed, run or any config field "
                        "(default env,method)")
    p.add_argument("--at-steps", dest="at_steps", type=parse_steps, nargs="+", action="extend", metavar="N",
                   help="env steps for the cover, paired, kitchen and zero-shot tables, e.g. 1e6 2e6 (default: the last "
                        "evaluation of each run)")
    p.add_argument("--protocol", choices=COVER_PROTOCOLS, default="authors",
                   help="CoverCoords protocol of the periodic evaluation (default authors)")
    p.add_argument("--align", choices=ALIGN_RULES, default="exact",
                   help="curves: average runs evaluated at exactly the same env steps (exact, default) or carry "
                        "each run's last evaluation forward to its group's steps (carry)")
    p.add_argument("--table", dest="tables", type=parse_tables, action="extend", metavar="NAMES",
                   help=f"comma-separated tables to print: {', '.join(TABLES)} (default: {', '.join(DEFAULT_TABLES)})")
    p.add_argument("--format", choices=FORMATS, default="table", help="table (aligned text), csv or markdown")
    p.add_argument("--plot", metavar="OUT.png", help="also draw the coverage curves (mean ± std) to this file")


# ---------------------------------------------------------------- cells


def fmt_pm(mean: float | None, std: float | None, digits: int) -> str:
    """``mean ± std``; just the mean when std is undefined (one run); ``–`` when there is no value."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    if std is None or math.isnan(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def fmt_interval(low: float | None, high: float | None, digits: int) -> str:
    """``[low, high]``; ``–`` when undefined (fewer than two runs)."""
    if low is None or high is None or math.isnan(low) or math.isnan(high):
        return "–"
    return f"[{low:.{digits}f}, {high:.{digits}f}]"


def fmt_steps(value: int | None) -> str:
    return "–" if value is None else f"{value:,}"


def fmt_range(lo: int | None, hi: int | None) -> str:
    if lo is None or hi is None:
        return "–"
    return fmt_steps(lo) if lo == hi else f"{lo:,}–{hi:,}"


def fmt_value(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


# ---------------------------------------------------------------- tables


@dataclass
class Table:
    """One output table: ``data`` (raw numbers, for csv) and the rows shown by the text formats."""

    name: str
    title: str
    data: pl.DataFrame
    headers: list[str]
    rows: list[list[str]]
    right: set[int]  # indexes of right-aligned (numeric) columns


def _shown(data: pl.DataFrame, keys: Sequence[str], cells: dict[str, Callable[[dict[str, Any]], str]]) -> tuple[
        list[str], list[list[str]], set[int]]:
    """Headers, string rows and right-aligned column indexes: the key columns, then ``cells`` (header → cell)."""
    headers = [*keys, *cells]
    rows = [[fmt_value(r[k]) for k in keys] + [cell(r) for cell in cells.values()] for r in data.iter_rows(named=True)]
    return headers, rows, set(range(len(keys), len(headers)))


def _steps_first(rows: list[list[str]], right: set[int]) -> list[list[str]]:
    """Rows whose first cell is an env-step count, shown with thousands separators and right-aligned."""
    right.add(0)
    return [[fmt_steps(int(row[0]))] + row[1:] for row in rows]


def _cover_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    if args.at_steps:
        data = analysis.cover_at_steps(runs, args.at_steps, args.by, args.protocol)
        title = f"CoverCoords ({args.protocol} protocol) at env steps: mean ± std over seeds"
        keys: list[str] = ["steps", *args.by]
    else:
        data = analysis.final_cover(runs, args.by, args.protocol).drop("steps")
        title = f"CoverCoords ({args.protocol} protocol), last evaluation of each run: mean ± std over seeds"
        keys = list(args.by)
    cells = {
        "CoverCoords": lambda r: fmt_pm(r["mean"], r["std"], 1),
        "95 % CI": lambda r: fmt_interval(r["ci_low"], r["ci_high"], 1),
        "n": lambda r: str(r["n_seeds"]),
        "evaluated at": lambda r: fmt_range(r["eval_steps_min"], r["eval_steps_max"]),
    }
    headers, rows, right = _shown(data, keys, cells)
    if args.at_steps:
        rows = _steps_first(rows, right)
    return Table("cover", title, data, headers, rows, right)


def _paired_rows(data: pl.DataFrame, digits: int, keys: Sequence[str] = ("steps", "env", "a", "b")) -> tuple[
        list[str], list[list[str]], set[int]]:
    """The shown columns of a :func:`rsd.analysis.paired_at_steps` table, differences to ``digits`` decimals."""
    cells = {
        "a - b": lambda r: f"{r['mean_diff']:+.{digits}f}",
        "95 % CI": lambda r: fmt_interval(r["ci_low"], r["ci_high"], digits),
        "p (paired)": lambda r: f"{r['p_value']:.3f}",
        "seeds a > b / a < b / pairs": lambda r: f"{r['wins']} / {r['losses']} / {r['n_pairs']}",
    }
    headers, rows, right = _shown(data, keys, cells)
    return headers, _steps_first(rows, right), right


def _paired_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.paired_at_steps(runs, args.at_steps, args.by, args.protocol)
    headers, rows, right = _paired_rows(data, 1)
    title = (f"CoverCoords ({args.protocol} protocol), groups compared seed by seed: mean difference, bootstrap "
             "interval, exact sign-flip test")
    return Table("paired", title, data, headers, rows, right)


def _kitchen_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.kitchen_tasks_table(runs, args.at_steps or None, args.by)
    cells = {
        "tasks (of 6)": lambda r: fmt_pm(r["tasks_mean"], r["tasks_std"], 2),
        "95 % CI": lambda r: fmt_interval(r["tasks_ci_low"], r["tasks_ci_high"], 2),
        "tasks (of 7)": lambda r: fmt_pm(r["tasks_all_mean"], r["tasks_all_std"], 2),
        "n": lambda r: str(r["n_seeds"]),
    }
    keys = ["steps", *args.by] if args.at_steps else list(args.by)
    for task in KITCHEN_TASKS:
        cells_rate = f"rate_{task}"
        if data.height and data[cells_rate].is_not_null().any():
            cells[task.replace("_", " ")] = lambda r, c=cells_rate: "–" if r[c] is None else f"{r[c]:.2f}"
    headers, rows, right = _shown(data, keys, cells)
    if args.at_steps:
        rows = _steps_first(rows, right)
    title = ("Kitchen: tasks completed by the skills (any trajectory), mean ± std over seeds; per task, the "
             "fraction of seeds that completed it")
    return Table("kitchen", title, data, headers, rows, right)


def _kitchen_paired_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.paired_at_steps(runs, args.at_steps, args.by, score="kitchen")
    headers, rows, right = _paired_rows(data, 2)
    title = ("Kitchen: tasks completed (of 6), groups compared seed by seed: mean difference, bootstrap interval, "
             "exact sign-flip test")
    return Table("kitchen-paired", title, data, headers, rows, right)


def _zero_shot_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.zero_shot_table(runs, args.by, args.at_steps or None)
    cells = {
        "FD": lambda r: fmt_pm(r["fd_mean"], r["fd_std"], 2),
        "AR": lambda r: fmt_pm(r["ar_mean"], r["ar_std"], 3),
        "AR 95 % CI": lambda r: fmt_interval(r["ar_ci_low"], r["ar_ci_high"], 3),
        "n": lambda r: str(r["n_seeds"]),
        "goals": lambda r: fmt_value(r["goals"]),
        "evaluated at": lambda r: fmt_range(r["eval_steps_min"], r["eval_steps_max"]),
    }
    keys = ["steps", *args.by] if args.at_steps else list(args.by)
    headers, rows, right = _shown(data, [*keys, "protocol", "success_rule"], cells)
    if args.at_steps:
        rows = _steps_first(rows, right)
        title = "Zero-shot goal reaching (eval.parquet) at env steps: FD and AR, mean ± std over seeds"
    else:
        title = "Zero-shot goal reaching (eval.parquet, latest evaluation per run): FD and AR, mean ± std over seeds"
    return Table("zero-shot", title, data, headers, rows, right)


def _zero_shot_paired_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.paired_at_steps(runs, args.at_steps, args.by, score="ar")
    headers, rows, right = _paired_rows(data, 3, ("steps", "env", "success_rule", "a", "b"))
    title = ("Zero-shot AR, groups (with their protocol) compared seed by seed: mean difference, bootstrap interval, "
             "exact sign-flip test")
    return Table("zero-shot-paired", title, data, headers, rows, right)


def _eval_cover_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.eval_cover_table(runs, args.by)
    cells = {
        "CoverCoords": lambda r: fmt_pm(r["mean"], r["std"], 1),
        "n": lambda r: str(r["n_seeds"]),
        "trajectories": lambda r: fmt_value(r["trajectories"]),
        "evaluated at": lambda r: fmt_range(r["eval_steps_min"], r["eval_steps_max"]),
    }
    headers, rows, right = _shown(data, [*args.by, "protocol"], cells)
    title = "CoverCoords from eval.parquet (latest evaluation per run): mean ± std over seeds"
    return Table("eval-cover", title, data, headers, rows, right)


def _curves_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.coverage_curves(runs, args.by, args.protocol, args.align)
    cells = {
        "env steps": lambda r: fmt_steps(r["env_steps"]),
        "CoverCoords": lambda r: fmt_pm(r["mean"], r["std"], 1),
        "n": lambda r: str(r["n_seeds"]),
    }
    headers, rows, right = _shown(data, list(args.by), cells)
    title = f"CoverCoords ({args.protocol} protocol) over env steps ({args.align} alignment): mean ± std over seeds"
    return Table("curves", title, data, headers, rows, right)


def _runs_table(runs: Runs, args: argparse.Namespace) -> Table:
    from rsd import analysis

    data = analysis.runs_overview(runs, args.protocol)
    cells = {
        "epochs": lambda r: str(r["epochs"]),
        "env steps": lambda r: f"{fmt_steps(r['last_env_steps'])} / {fmt_steps(r['total_env_steps'])}",
        "status": lambda r: "done" if r["complete"] else "in progress",
        "CoverCoords": lambda r: fmt_value(r["last_cover"]),
        EVAL_FILE: lambda r: "yes" if r["has_eval"] else "–",
    }
    headers, rows, right = _shown(data, ["run", "env", "method", "seed", "preset"], cells)
    right -= {len(headers) - 1, len(headers) - 3}
    return Table("runs", f"Runs ({runs.runs.height})", data, headers, rows, right)


_BUILDERS: dict[str, Callable[[Runs, argparse.Namespace], Table]] = {
    "cover": _cover_table,
    "paired": _paired_table,
    "kitchen": _kitchen_table,
    "zero-shot": _zero_shot_table,
    "eval-cover": _eval_cover_table,
    "curves": _curves_table,
    "runs": _runs_table,
}


_EVAL_TABLES = ("zero-shot", "eval-cover")


def build_tables(runs: Runs, args: argparse.Namespace, note: Callable[[str], None]) -> list[Table]:
    """The requested tables that have data; ``note`` is told about those left out and why."""
    names = list(dict.fromkeys(args.tables or DEFAULT_TABLES))
    from_evals = [n for n in names if n in _EVAL_TABLES]
    if from_evals and not runs.has_evals:
        left_out = f"{' and '.join(from_evals)} table{'s' if len(from_evals) > 1 else ''}"
        note(f"no run has {EVAL_FILE} (written by the periodic evaluation and `rsd eval`); {left_out} skipped")
        names = [n for n in names if n not in _EVAL_TABLES]
    if "paired" in names and not args.at_steps:
        note("the paired table compares runs at equal env steps: give --at-steps N; paired table skipped")
        names.remove("paired")
    tables = []
    for name in names:
        table = _BUILDERS[name](runs, args)
        if table.data.height == 0 and name == "paired":
            note("no two groups share a seed at the given steps; paired table skipped")
            continue
        if table.data.height == 0 and name == "kitchen":
            if args.tables:  # asked for by name: say why it is missing (by default it shows only for kitchen runs)
                note("no run has a kitchen evaluation (eval_kitchen_tasks in metrics.parquet); kitchen table skipped")
            continue
        if name == "kitchen" and args.at_steps:  # the appendix's comparison: the groups paired by seed
            tables.append(table)
            paired = _kitchen_paired_table(runs, args)
            if paired.data.height:
                tables.append(paired)
            continue
        if table.data.height == 0:
            task = "zero-shot (task 'goal')" if name == "zero-shot" else "CoverCoords (task 'cover')"
            note(f"{EVAL_FILE} holds no {task} rows; {name} table skipped")
            continue
        tables.append(table)
        if name == "zero-shot" and args.at_steps and "paired" in names:  # AR, the groups paired by seed
            paired = _zero_shot_paired_table(runs, args)
            if paired.data.height:
                tables.append(paired)
    return tables


# ---------------------------------------------------------------- rendering


def render_text(table: Table) -> str:
    """Aligned plain text: title, header, dashes, rows; numeric columns right-aligned."""
    widths = [max(len(h), *(len(r[i]) for r in table.rows)) if table.rows else len(h)
              for i, h in enumerate(table.headers)]

    def line(cells: Sequence[str]) -> str:
        parts = [c.rjust(w) if i in table.right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return "  ".join(parts).rstrip()

    body = [line(table.headers), line(["-" * w for w in widths]), *(line(r) for r in table.rows)]
    return "\n".join([table.title, *body])


def render_markdown(table: Table) -> str:
    """A GitHub-flavoured pipe table under a ``###`` heading."""

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    rule = ["---:" if i in table.right else ":---" for i in range(len(table.headers))]
    return "\n".join([f"### {table.title}", "", line(table.headers), "|" + "|".join(rule) + "|",
                      *(line(r) for r in table.rows)])


def render_csv(table: Table, titled: bool) -> str:
    """The raw numbers as CSV (nulls empty); with ``titled``, a ``# name: title`` line first."""
    text = table.data.write_csv()
    return f"# {table.name}: {table.title}\n{text}" if titled else text


def render(tables: Sequence[Table], fmt: str) -> str:
    if fmt == "csv":
        return "\n".join(render_csv(t, titled=len(tables) > 1) for t in tables)
    draw = render_markdown if fmt == "markdown" else render_text
    return "\n\n".join(draw(t) for t in tables) + "\n"


# ---------------------------------------------------------------- command


def _error(message: str) -> int:
    print(f"rsd: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _plot(runs: Runs, args: argparse.Namespace) -> int | None:
    """Draw the coverage curves to ``args.plot``; an exit code on failure, else None."""
    from pathlib import Path

    from rsd import analysis

    curves = analysis.coverage_curves(runs, args.by, args.protocol, args.align)
    if curves.height == 0:
        print("rsd: note: no periodic CoverCoords evaluation in any run yet; the plot is empty", file=sys.stderr)
    out = Path(args.plot)
    if out.is_dir():
        return _error(f"--plot {str(out)!r} is a folder; name the picture file to write (e.g. {out / 'coverage.png'})")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        title = f"CoverCoords ({args.protocol} protocol): mean ± std over seeds"
        analysis.plot_coverage(curves, out, args.by, title=title)
    except (OSError, ValueError) as e:
        reason = (e.strerror or str(e)).lower() if isinstance(e, OSError) and e.strerror else str(e)
        return _error(f"cannot write the plot {str(out)!r}: {reason}")
    print(f"rsd: wrote {out}", file=sys.stderr)
    return None


def group_warnings(runs: Runs, by: list[str]) -> list[str]:
    """What makes a group's statistics suspect: runs made by different code (rsd version or git commit), or two
    runs of one seed (counted twice in means, intervals and paired tests)."""
    import polars as pl

    table = runs.runs
    keys = [k for k in by if k in table.columns]
    warnings = []
    made_by = [c for c in ("rsd_version", "git_commit") if c in table.columns]
    for group, frame in table.group_by(keys or [pl.lit(True)], maintain_order=True):
        name = ", ".join(f"{k}={v}" for k, v in zip(keys, group)) if keys else "all runs"
        if made_by:
            codes = frame.select([pl.col(c).cast(pl.String).fill_null("?") for c in made_by]).unique()
            if codes.height > 1:
                listed = "; ".join(" ".join(row) for row in codes.rows())
                warnings.append(f"group {name} mixes runs made by different code ({listed})")
        seeds = frame.group_by("seed").agg(pl.col("run")).filter(pl.col("run").list.len() > 1)
        for seed, names in seeds.iter_rows():
            warnings.append(f"group {name} has {len(names)} runs of seed {seed} ({', '.join(names)}); "
                            "means and tests count each of them")
    return warnings


def _summary_line(runs: Runs) -> str:
    running = runs.runs.height - int(runs.runs["complete"].sum())
    parts = [f"{runs.runs.height} run{'s' if runs.runs.height != 1 else ''}"]
    if running:
        parts.append(f"{running} in progress")
    if runs.skipped:
        parts.append(f"{len(runs.skipped)} skipped")
    return "rsd analyze: " + ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    from rsd import analysis

    if args.at_steps:  # --at-steps 1e6,2e6 3e6 arrives as [[1000000, 2000000], [3000000]]
        args.at_steps = sorted({s for group in args.at_steps for s in group})
    runs = analysis.load_runs(args.run_dirs, columns=())
    for skipped in runs.skipped:
        print(f"rsd: warning: skipped {skipped}", file=sys.stderr)
    if len(runs) == 0:
        return _error(f"no usable run folders in {', '.join(args.run_dirs)}; see the warnings above "
                      "(a run folder holds config.json and metrics.parquet)")
    print(_summary_line(runs), file=sys.stderr)
    for warning in group_warnings(runs, args.by):
        print(f"rsd: warning: {warning}", file=sys.stderr)
    try:
        tables = build_tables(runs, args, lambda text: print(f"rsd: note: {text}", file=sys.stderr))
        if tables:
            sys.stdout.write(render(tables, args.format))
        if args.plot:
            failed = _plot(runs, args)
            if failed is not None:
                return failed
    except analysis.AnalysisError as e:
        return _error(str(e))
    return 0
