"""Synthetic run folders for the `rsd analyze` tests, written the way the trainer and `rsd eval` write them.

config.json has the shape ``RunDir.create`` gives it (versions, config hash, creation time, the full resolved
config), metrics.parquet is written by ``rsd.storage.runlog.MetricsLog`` (so its types are the trainer's), and
eval.parquet follows ``rsd.storage.results.eval_schema``. Nothing here imports torch.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from rsd import config as config_mod
from rsd.storage.results import cover_column, eval_schema
from rsd.storage.runlog import MetricsLog, atomic_write_json, run_name

STEPS_PER_EPOCH = 1_000


def write_config(folder: Path, env: str, method: str, seed: int, *, preset: str = "cpu",
                 **overrides: Any) -> dict[str, Any]:
    """config.json as RunDir.create writes it; returns the config dict."""
    cfg = config_mod.resolve(config_mod.make_config(preset, method, env, seed=seed, **overrides))
    info = {"rsd_version": "0.1.0", "torch_version": "2.0.0", "config_hash": config_mod.config_hash(cfg),
            "created": "2026-01-01T12:00:00"}
    data = config_mod.to_dict(cfg)
    atomic_write_json(folder / "config.json", {**info, "config": data})
    return data


def metrics_rows(epochs: int, covers: Mapping[int, float], *, steps_per_epoch: int = STEPS_PER_EPOCH,
                 column: str = cover_column("authors"), method: str = "rsd") -> list[dict[str, Any]]:
    """Rows like the trainer's: losses, counters, times; ``column`` = ``covers[i]`` on the row of the i-th epoch
    counted from 0 (its ``epoch`` says i + 1, the epochs trained)."""
    rows = []
    for epoch in range(epochs):
        row: dict[str, Any] = {"epoch": epoch + 1, "loss_phi": 0.5 / (epoch + 1), "loss_q": 1.0, "alpha": 0.01,
                               "env_steps": (epoch + 1) * steps_per_epoch, "grad_steps": epoch * 10,
                               "buffer_size": (epoch + 1) * steps_per_epoch, "train_cover_coords": epoch + 1,
                               "time_epoch": 0.1, "wall_time": 0.1 * (epoch + 1)}
        if method == "rsd":
            row.update(regret_mean=0.1 * epoch, population_size=3.0, population_entropy=1.0)
        if epoch in covers:
            row[column] = float(covers[epoch])
            row["time_eval"] = 0.05
        rows.append(row)
    return rows


def write_run(root: Path, env: str = "pointmaze-large", method: str = "rsd", seed: int = 0, *,
              covers: Mapping[int, float] | None = None, epochs: int | None = None, total_epochs: int | None = None,
              steps_per_epoch: int = STEPS_PER_EPOCH, column: str = cover_column("authors"), preset: str = "cpu",
              name: str | None = None, evals: pl.DataFrame | None = None, **config: Any) -> Path:
    """A run folder under ``root``.

    ``covers``: epoch → periodic CoverCoords (metrics column ``column``). ``epochs`` logged (default: one past
    the last cover epoch); ``total_epochs`` sets total_env_steps (default ``epochs``: a finished run; more =
    a run in progress). ``evals``: eval.parquet rows (see :func:`cover_evals`, :func:`goal_evals`).
    """
    covers = dict(covers or {})
    epochs = epochs if epochs is not None else (max(covers) + 1 if covers else 1)
    total = (total_epochs or epochs) * steps_per_epoch
    folder = Path(root) / (name or run_name(config_mod.make_config(preset, method, env, seed=seed),
                                            dt.datetime(2026, 1, 1, 12, 0, seed % 60)))
    folder.mkdir(parents=True)
    (folder / "checkpoints").mkdir()
    # steps_per_epoch = trajectories_per_epoch × max_path_length, as in a real run.
    write_config(folder, env, method, seed, preset=preset, total_env_steps=total, trajectories_per_epoch=4,
                 max_path_length=steps_per_epoch // 4, **config)
    log = MetricsLog(folder)
    for row in metrics_rows(epochs, covers, steps_per_epoch=steps_per_epoch, column=column, method=method):
        log.append(row, write=False)
    log.write()
    if evals is not None:
        evals.with_columns(pl.lit(folder.name).alias("run")).write_parquet(folder / "eval.parquet")
    return folder


def _eval_frame(rows: list[dict[str, Any]]) -> pl.DataFrame:
    schema: Any = eval_schema()  # typed dict[str, object] in rsd.storage.results to keep polars out of its imports
    return pl.DataFrame(rows, schema=schema)


def _common(env: str, method: str, seed: int, epoch: int, task: str, protocol: str, index: int,
            steps_per_epoch: int) -> dict[str, Any]:
    return {"run": "", "env": env, "method": method, "seed": seed, "epoch": epoch,
            "env_steps": epoch * steps_per_epoch, "task": task, "protocol": protocol, "index": index,
            "evaluated_at": "2026-01-01T13:00:00"}


def cover_evals(evaluations: Mapping[tuple[int, str], Sequence[Sequence[tuple[int, int]]]], *,
                env: str = "pointmaze-large", method: str = "rsd", seed: int = 0,
                steps_per_epoch: int = STEPS_PER_EPOCH) -> pl.DataFrame:
    """eval.parquet cover rows: ``{(epoch, protocol): [cells of trajectory 0, cells of trajectory 1, …]}``."""
    rows = []
    for (epoch, protocol), trajectories in evaluations.items():
        for i, cells in enumerate(trajectories):
            rows.append({**_common(env, method, seed, epoch, "cover", protocol, i, steps_per_epoch),
                         "skill": [0.1, -0.2], "cell_x": [c[0] for c in cells], "cell_y": [c[1] for c in cells],
                         "final_x": 1.0, "final_y": 2.0})
    return _eval_frame(rows)


def goal_evals(evaluations: Mapping[tuple[int, str, str], Sequence[tuple[float, bool]]], *,
               env: str = "pointmaze-large", method: str = "rsd", seed: int = 0,
               steps_per_epoch: int = STEPS_PER_EPOCH) -> pl.DataFrame:
    """eval.parquet goal rows: ``{(epoch, protocol, success_rule): [(final_distance, success) per goal]}``."""
    rows = []
    for (epoch, protocol, rule), goals in evaluations.items():
        for i, (distance, success) in enumerate(goals):
            rows.append({**_common(env, method, seed, epoch, "goal", protocol, i, steps_per_epoch),
                         "skill": [0.0, 0.0], "goal_x": 3.0, "goal_y": 4.0, "final_distance": distance,
                         "success": success, "arrival_step": 10 if success else None, "threshold": 0.5,
                         "success_rule": rule, "final_x": 3.0, "final_y": 4.0})
    return _eval_frame(rows)


def both(*frames: pl.DataFrame) -> pl.DataFrame:
    """Cover and goal rows in one eval.parquet frame."""
    return pl.concat(frames, how="vertical")
