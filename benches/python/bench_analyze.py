"""`rsd analyze` on many runs: load time and polars aggregation time (median of a few repeats).

Builds ``--runs`` synthetic run folders (default 300: 4 envs × 5 methods × 15 seeds) of ``--rows`` metric
rows each (default 1,000 epochs, a periodic CoverCoords every 10th) in a temporary folder, shaped like the
trainer's (config.json as ``RunDir.create`` writes it, ~25 metrics columns), then times

* load: ``load_runs([root], columns=())`` (what the command reads) and ``load_runs([root])`` (every column);
* aggregate: coverage curves (exact and carry), CoverCoords at 5 steps, final CoverCoords, and with
  ``--evals`` the zero-shot and eval.parquet CoverCoords tables;
* the whole command once, in a fresh interpreter (``python -m rsd analyze ROOT``), for the start-up cost.

    python benches/python/bench_analyze.py [--runs 300] [--rows 1000] [--repeats 5] [--evals]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from rsd import analysis
from rsd import config as config_mod
from rsd.storage.results import cover_column, eval_schema

ENVS = ("pointmaze-large", "antmaze-medium", "antmaze-large", "ant")
STEPS_PER_EPOCH = 4_800
EVAL_EVERY = 10
LOSS_COLUMNS = ("loss_phi", "loss_lambda", "lambda", "constraint", "loss_q", "loss_pi", "loss_alpha", "alpha",
                "q_mean", "log_pi", "reward_mean", "time_generator", "time_collect", "time_sample",
                "time_representation", "time_sac", "time_epoch")


def metrics_frame(rows: int, rng: np.random.Generator) -> pl.DataFrame:
    """A metrics.parquet as the trainer writes it: int counters, float losses/times, null off-evaluation."""
    epoch = np.arange(rows)
    cover = np.where(epoch % EVAL_EVERY == EVAL_EVERY - 1, 40 * (1 - np.exp(-epoch / 300)) + rng.normal(0, 2, rows),
                     np.nan)
    data: dict[str, object] = {"epoch": epoch, "env_steps": (epoch + 1) * STEPS_PER_EPOCH,
                               "grad_steps": (epoch + 1) * 150, "buffer_size": (epoch + 1) * STEPS_PER_EPOCH,
                               "train_cover_coords": epoch // 5}
    data |= {name: rng.random(rows) for name in LOSS_COLUMNS}
    data["wall_time"] = np.cumsum(rng.random(rows))
    frame = pl.DataFrame(data)
    return frame.with_columns(pl.Series(cover_column("authors"), cover).fill_nan(None),
                              pl.Series("time_eval", np.where(np.isnan(cover), np.nan, 1.0)).fill_nan(None))


def eval_frame(run: str, env: str, method: str, seed: int, last_epoch: int, rng: np.random.Generator) -> pl.DataFrame:
    """eval.parquet of one evaluation: 100 cover trajectories (~20 cells each) and 50 goals × 2 rules."""
    common = {"run": run, "env": env, "method": method, "seed": seed, "epoch": last_epoch,
              "env_steps": last_epoch * STEPS_PER_EPOCH, "evaluated_at": "2026-01-01T12:00:00"}
    rows = [{**common, "task": "cover", "protocol": "authors", "index": i,
             "cell_x": rng.integers(0, 12, 20).tolist(), "cell_y": rng.integers(0, 9, 20).tolist()}
            for i in range(100)]
    rows += [{**common, "task": "goal", "protocol": method, "index": i, "success_rule": rule,
              "final_distance": float(rng.random() * 5), "success": bool(rng.random() < 0.4)}
             for rule in ("early-stop", "final-distance") for i in range(50)]
    schema: Any = eval_schema()  # typed dict[str, object] in rsd.storage.results to keep polars out of its imports
    return pl.DataFrame(rows, schema=schema)


def build(root: Path, runs: int, rows: int, evals: bool) -> None:
    rng = np.random.default_rng(0)
    for k in range(runs):
        env, method, seed = ENVS[k % 4], config_mod.METHODS[(k // 4) % 5], k // 20
        cfg = config_mod.resolve(config_mod.make_config("cpu", method, env, seed=seed,
                                                        total_env_steps=rows * STEPS_PER_EPOCH))
        folder = root / f"{env}__{method}__{seed}__20260101-120000"
        folder.mkdir()
        info = {"rsd_version": "0.1.0", "torch_version": "2.0.0", "config_hash": config_mod.config_hash(cfg),
                "created": "2026-01-01T12:00:00", "config": config_mod.to_dict(cfg)}
        (folder / "config.json").write_text(json.dumps(info, indent=2))
        metrics_frame(rows, rng).write_parquet(folder / "metrics.parquet")
        if evals:
            eval_frame(folder.name, env, method, seed, rows, rng).write_parquet(folder / "eval.parquet")


def median_s(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm the file cache and polars
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--rows", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--evals", action="store_true", help="also write an eval.parquet per run and time its tables")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        build(root, args.runs, args.rows, args.evals)
        print(f"built {args.runs} runs × {args.rows} rows{' + eval.parquet' if args.evals else ''} "
              f"in {time.perf_counter() - t0:.1f} s")
        runs = analysis.load_runs([root], columns=())
        assert len(runs) == args.runs and not runs.skipped, runs.skipped
        print(f"metrics frame: {runs.metrics.height:,} rows × {runs.metrics.width} columns "
              f"(all columns: {analysis.load_runs([root]).metrics.width})")
        timings: dict[str, Callable[[], object]] = {
            "load (columns the command reads)": lambda: analysis.load_runs([root], columns=()),
            "load (every column)": lambda: analysis.load_runs([root]),
        }
        steps = [100_000, 500_000, 1_000_000, 2_000_000, 4_000_000]
        aggregations: dict[str, Callable[[], object]] = {
            "coverage_curves exact": lambda: analysis.coverage_curves(runs),
            "coverage_curves carry": lambda: analysis.coverage_curves(runs, align="carry"),
            "cover_at_steps (5 steps)": lambda: analysis.cover_at_steps(runs, steps),
            "final_cover": lambda: analysis.final_cover(runs),
        }
        if args.evals:
            aggregations["zero_shot_table"] = lambda: analysis.zero_shot_table(runs)
            aggregations["eval_cover_table"] = lambda: analysis.eval_cover_table(runs)
        print(f"{'step':42s} {'median s':>9s}")
        for name, fn in timings.items():
            print(f"{name:42s} {median_s(fn, args.repeats):9.3f}")
        total = 0.0
        for name, fn in aggregations.items():
            seconds = median_s(fn, args.repeats)
            total += seconds
            print(f"{name:42s} {seconds:9.3f}")
        print(f"{'aggregation total (polars)':42s} {total:9.3f}")
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "rsd", "analyze", str(root)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        print(f"{'rsd analyze ROOT (fresh interpreter, once)':42s} {time.perf_counter() - t0:9.3f}")


if __name__ == "__main__":
    main()
