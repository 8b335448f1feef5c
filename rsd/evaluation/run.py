"""Evaluating a trained agent and storing the result in its run folder (eval.parquet, population.parquet).

`evaluate_agent` is shared by the periodic evaluation inside `rsd train` and by `rsd eval` (rsd.cli.eval, which
loads a checkpoint's networks, not its replay buffer, with `rsd.load`). Every evaluation samples from its
own seeded generators inside a forked torch RNG, so evaluating never changes training.
"""

from __future__ import annotations

import dataclasses

import datetime as _dt
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from rsd.config import TrainConfig
from rsd.envs import env_spec
from rsd.evaluation.cover import CoverResult, Rollouts, cover_coords, rollout
from rsd.evaluation.kitchen import KitchenResult, evaluation_skills, kitchen_tasks
from rsd.evaluation.zeroshot import GoalResult, has_goals, reach_goals, variants_for
from rsd.methods.population import population_of, sample_population
from rsd.storage.results import (
    EVAL_FILE,
    EVAL_KEY,
    POPULATION_FILE,
    cover_column,
    eval_schema,
    population_schema,
)
from rsd.storage.runfiles import (
    RunFileError,
    read_parquet_checked,
    verify,
    write_parquet_checked,
)
from rsd.storage.runlog import RunDirError
from rsd.envs.collect import Collector

#: Seeds of the evaluation streams (fixed, so every checkpoint of every run sees the same skills and goals).
EVAL_ENV_SEED, EVAL_GOAL_SEED = 23456, 0


@dataclass
class EvalRequest:
    """What to evaluate."""

    protocols: Sequence[str] = ("authors",)
    zero_shot: bool = True
    success_rule: str = "early-stop"
    goal_deterministic: bool = False
    #: overrides the protocols' trajectory counts (tests)
    num_trajectories: int | None = None
    #: the evaluation's random streams (skills, policy noise, goals); None: the run's own evaluation stream,
    #: ``stream_seed(cfg.seed, EVAL_STREAM)``, the one rule for training's evaluations and `rsd eval`, so both
    #: give the same numbers for the same checkpoint
    seed: int | None = None


@dataclass
class EvalOutcome:
    epoch: int
    env_steps: int
    covers: list[CoverResult] = field(default_factory=list)
    goals: list[GoalResult] = field(default_factory=list)
    #: the kitchen: the tasks its skills complete
    kitchen: KitchenResult | None = None
    #: RSD: (member ids, means [M, d], stds [M, d], weights [M]) of P_z at this epoch
    population: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    #: RSD: one batch of trajectories with skills drawn from P_z (for the population picture, Fig. 6)
    population_rollouts: Rollouts | None = None
    seconds: float = 0.0

    def metrics(self) -> dict[str, float]:
        """The metrics.parquet columns of this evaluation."""
        row: dict[str, float] = {cover_column(c.protocol): float(c.cover_coords) for c in self.covers}
        for g in self.goals:
            row[f"eval_fd_{g.variant}"] = g.fd
            row[f"eval_ar_{g.variant}"] = g.ar
        if self.kitchen is not None:
            row.update(self.kitchen.metrics())
        return row

    def summary(self) -> str:
        parts = [f"CoverCoords {c.cover_coords} ({c.protocol})" for c in self.covers]
        parts += [f"{g.variant}: FD {g.fd:.3f} AR {g.ar:.3f}" for g in self.goals]
        if self.kitchen is not None:
            parts.append(f"kitchen tasks {self.kitchen.tasks}/6 ({self.kitchen.tasks_all}/7)")
        return f"epoch {self.epoch} ({self.env_steps:,} env steps): " + ", ".join(parts)


def evaluation_seed(cfg: TrainConfig) -> int:
    """The seed of a run's evaluations: its own stream, whoever evaluates (training or `rsd eval`)."""
    from rsd.seeds import EVAL_STREAM, stream_seed

    return stream_seed(cfg.seed, EVAL_STREAM)


def evaluate_agent(cfg: TrainConfig, method: Any, agent: Any, request: EvalRequest, *, epoch: int, env_steps: int,
                   generator: Any = None) -> EvalOutcome:
    """CoverCoords under each requested protocol and, on an env with goals (the mazes, a registered env's
    ``goals``), zero-shot goal reaching for each variant; on the kitchen, the tasks completed instead."""
    t = time.perf_counter()
    device = torch.device(cfg.device)
    if request.seed is None:
        request = dataclasses.replace(request, seed=evaluation_seed(cfg))
    outcome = EvalOutcome(epoch=epoch, env_steps=env_steps)
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []), Collector.make(
        cfg.env, cfg.trajectories_per_epoch, seed=EVAL_ENV_SEED, max_episode_steps=cfg.max_path_length,
        device=device, obs_type=cfg.obs_type, frame_stack=cfg.frame_stack, kitchen_control=cfg.kitchen_control,
    ) as collector:
        torch.manual_seed(request.seed)
        discrete = cfg.skill_type == "discrete"
        # An env with tasks (the kitchen) has no floor to cover: its score is the tasks completed, and CoverCoords
        # is not computed. Both come from the env's registration.
        tasks = env_spec(cfg.env).tasks
        for protocol in request.protocols if not tasks else ():
            outcome.covers.append(cover_coords(collector, agent.act, method.skill_dim, protocol=protocol,
                                               prior=method.prior_skills, seed=request.seed,
                                               num_trajectories=request.num_trajectories, discrete=discrete))
        if tasks:
            skills = evaluation_skills(method.skill_dim, discrete, method.prior_skills, request.seed)
            outcome.kitchen = kitchen_tasks(collector, agent.act, skills)
        if request.zero_shot and has_goals(cfg.env):
            for variant in variants_for(cfg.method):
                outcome.goals.append(reach_goals(collector, agent, method, cfg.env, variant,
                                                 success_rule=request.success_rule,
                                                 deterministic=request.goal_deterministic,
                                                 goal_seed=EVAL_GOAL_SEED, seed=request.seed))
        if generator is not None:
            outcome.population = population_of(generator, method.skill_dim)
            if len(outcome.population[0]):
                z = sample_population(*outcome.population[1:], collector.num_envs, request.seed)
                outcome.population_rollouts = rollout(collector, agent.act, z, deterministic=False)
    outcome.seconds = time.perf_counter() - t
    return outcome


# ---------------------------------------------------------------- eval.parquet


def _common(cfg: TrainConfig, run: str, outcome: EvalOutcome, task: str, protocol: str, index: int,
            stamp: str) -> dict[str, Any]:
    return {"run": run, "env": cfg.env, "method": cfg.method, "seed": cfg.seed, "epoch": outcome.epoch,
            "env_steps": outcome.env_steps, "task": task, "protocol": protocol, "index": index,
            "evaluated_at": stamp}


def eval_rows(cfg: TrainConfig, run: str, outcome: EvalOutcome) -> pl.DataFrame:
    """One row per evaluated trajectory (CoverCoords) and per goal (zero-shot), schema `results.eval_schema`."""
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    rows: list[dict[str, Any]] = []
    for c in outcome.covers:
        for i, cells in enumerate(c.cells):
            rows.append({**_common(cfg, run, outcome, "cover", c.protocol, i, stamp),
                         "skill": c.rollouts.skills[i].astype(float).tolist(),
                         "cell_x": cells[:, 0].tolist(), "cell_y": cells[:, 1].tolist(),
                         "final_x": float(c.rollouts.xy[i, -1, 0]), "final_y": float(c.rollouts.xy[i, -1, 1])})
    if outcome.kitchen is not None:
        k = outcome.kitchen
        for i in range(k.rollouts.num):
            rows.append({**_common(cfg, run, outcome, "kitchen", "skills", i, stamp),
                         "skill": k.rollouts.skills[i].astype(float).tolist(),
                         "kitchen_tasks": [t for t, d in zip(k.tasks_named, k.done[i], strict=True) if d],
                         "final_x": float(k.rollouts.xy[i, -1, 0]), "final_y": float(k.rollouts.xy[i, -1, 1])})
    for g in outcome.goals:
        for i in range(len(g.goals)):
            arrival = int(g.arrival_step[i])
            rows.append({**_common(cfg, run, outcome, "goal", g.variant, i, stamp),
                         "skill": g.rollouts.skills[i].astype(float).tolist(),
                         "goal_x": float(g.goals[i, 0]), "goal_y": float(g.goals[i, 1]),
                         "final_distance": float(g.final_distance[i]), "success": bool(g.success[i]),
                         "arrival_step": arrival if arrival >= 0 else None, "threshold": g.threshold,
                         "success_rule": g.success_rule,
                         "final_x": float(g.final_xy[i, 0]), "final_y": float(g.final_xy[i, 1])})
    return pl.DataFrame(rows, schema=eval_schema())


def population_rows(run: str, outcome: EvalOutcome) -> pl.DataFrame:
    schema = population_schema()
    if outcome.population is None:
        return pl.DataFrame(schema=schema)
    ids, means, stds, weights = outcome.population
    return pl.DataFrame([{"run": run, "epoch": outcome.epoch, "env_steps": outcome.env_steps, "member": int(m),
                          "weight": float(w), "mean": mu.tolist(), "std": sd.tolist()}
                         for m, mu, sd, w in zip(ids, means, stds, weights, strict=True)], schema=schema)


def replace_rows(path: Path, new: pl.DataFrame, key: Sequence[str]) -> pl.DataFrame:
    """Write ``path`` = its rows whose ``key`` does not occur in ``new``, plus ``new`` (atomically)."""
    if path.exists():
        try:
            old = read_parquet_checked(path)
        except RunFileError as e:
            raise RunDirError(f"{e}; move it away to start a new one") from None
        keys = new.select(list(key)).unique()
        old = old.join(keys, on=list(key), how="anti", nulls_equal=True)
        frame = pl.concat([old, new], how="diagonal_relaxed")
    else:
        frame = new
    frame = frame.sort(["epoch", *[k for k in key if k != "epoch"]], nulls_last=True, maintain_order=True)
    write_parquet_checked(path, frame)
    return frame


def check_rows(path: Path) -> pl.DataFrame | None:
    """The rows of ``path`` (eval.parquet or population.parquet) after checking its checksum; None when the
    run has none. RunDirError when the file is damaged or was deleted beside its checksum."""
    try:
        if not path.exists():
            verify(path)
            return None
        return read_parquet_checked(path)
    except RunFileError as e:
        raise RunDirError(f"{e}; nothing was changed") from None


def drop_rows_after(path: Path, epoch: int) -> None:
    """Drop the rows of epochs after ``epoch`` (a resumed run re-evaluates them)."""
    frame = check_rows(path)
    if frame is not None:
        kept = frame.filter(pl.col("epoch") <= epoch)
        if kept.height != frame.height:
            write_parquet_checked(path, kept)


def store(run_path: Path, cfg: TrainConfig, outcome: EvalOutcome) -> None:
    run = run_path.name
    replace_rows(run_path / EVAL_FILE, eval_rows(cfg, run, outcome), EVAL_KEY)
    if outcome.population is not None:
        replace_rows(run_path / POPULATION_FILE, population_rows(run, outcome), ("run", "epoch"))
