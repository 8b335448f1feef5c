"""The pictures of one evaluation, drawn into ``RUN/pictures/`` with `rsd.viz.plots` (PNG, matplotlib Agg).

    epoch_{E}_trajectories_{protocol}.png   the evaluated skills' trajectories in the maze (Fig. 5 left)
    epoch_{E}_representation_{protocol}.png the same trajectories in ψ (RSD) / φ (baselines) space (Fig. 5 right)
    epoch_{E}_goals_{variant}.png           zero-shot goals, reached or missed, and the trajectories to them
    epoch_{E}_population.png                RSD: P_z density in ψ-space with skills sampled from it (Fig. 6)
    population.png                          RSD: P_z at every evaluated epoch so far (Fig. 6, several stages)
    regret_entropy.png                      RSD: regret and P_z entropy over env steps (Fig. 7)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from rsd.config import TrainConfig
from rsd.storage.results import METRICS_FILE, PICTURES_DIR, POPULATION_FILE
from rsd.storage.runlog import read_metrics
from rsd.viz import plots

#: At most this many epochs are drawn in population.png (evenly spread, the latest always included).
MAX_POPULATION_PANELS = 6


def represent(method: Any, obs: np.ndarray) -> np.ndarray:
    """ψ (RSD) or φ (baselines) of observations [N, T+1, obs_dim], in batches of whole trajectories."""
    n, t1, d = obs.shape
    flat = torch.as_tensor(obs.reshape(-1, d), device=method.device)
    with torch.no_grad():
        rep = torch.cat([method.represent(chunk).float().cpu() for chunk in flat.split(8192)])
    return rep.numpy().reshape(n, t1, -1)


def draw_evaluation(run_path: Path, cfg: TrainConfig, method: Any, outcome: Any) -> list[Path]:
    """Every picture of ``outcome`` (an `rsd.evaluation.run.EvalOutcome`); returns the files written."""
    out = Path(run_path) / PICTURES_DIR
    e = f"epoch_{outcome.epoch:06d}"
    steps = f"{outcome.env_steps:,} env steps"
    label = "ψ" if cfg.method == "rsd" else "φ"
    # Pointmaze in the paper's orientation (antmaze drawing units); FD and the data stay in native units.
    paper_view = cfg.env == "pointmaze-large"
    written = []
    for c in outcome.covers:
        r = c.rollouts
        written.append(plots.maze_trajectories(
            cfg.env, r.xy, r.skills, out / f"{e}_trajectories_{c.protocol}.png", antmaze_units=paper_view,
            title=f"{cfg.method} on {cfg.env}, epoch {outcome.epoch} ({steps}): {r.num} skills, "
                  f"{c.protocol} protocol, CoverCoords {c.cover_coords}"))
        written.append(plots.representation_trajectories(
            represent(method, r.obs), r.skills, out / f"{e}_representation_{c.protocol}.png",
            title=f"{cfg.method}: the same trajectories in {label}-space (epoch {outcome.epoch})", axis_label=label))
    for g in outcome.goals:
        written.append(plots.zero_shot_goals(
            cfg.env, g.goals, g.rollouts.xy, g.success, out / f"{e}_goals_{g.variant}.png", threshold=g.threshold,
            antmaze_units=paper_view,
            title=f"{g.variant} zero-shot on {cfg.env}, epoch {outcome.epoch}: FD {g.fd:.2f}, AR {g.ar:.2f} "
                  f"({g.success_rule})"))
    if outcome.kitchen is not None:
        written.append(_kitchen_picture(run_path, out, outcome))
    if outcome.population is not None:
        written += _population_pictures(run_path, out, cfg, method, outcome)
    return written


def _kitchen_picture(run_path: Path, out: Path, outcome: Any) -> Path:
    """kitchen_tasks.png: the earlier evaluations' tasks (metrics.parquet) and this one's."""
    from rsd.envs.kitchen import METRA_TASKS, TASKS

    steps, rows = [], []
    metrics = run_path / METRICS_FILE
    columns = [f"eval_kitchen_{t}" for t in TASKS]
    if metrics.exists():
        frame = read_metrics(run_path)
        if set(columns) <= set(frame.columns):
            frame = frame.filter((pl.col("epoch") < outcome.epoch) & pl.col(columns[0]).is_not_null())
            steps += frame["env_steps"].to_list()
            rows += [[bool(v) for v in r] for r in frame.select(columns).rows()]
    steps.append(outcome.env_steps)
    rows.append(outcome.kitchen.completed.tolist())
    return plots.kitchen_tasks(np.asarray(steps), np.asarray(rows), TASKS, out / "kitchen_tasks.png",
                               counted=len(METRA_TASKS),
                               title=f"kitchen: tasks completed, {outcome.kitchen.tasks} of METRA's six at epoch "
                                     f"{outcome.epoch} ({outcome.kitchen.tasks_all} of seven)")


def _population_pictures(run_path: Path, out: Path, cfg: TrainConfig, method: Any, outcome: Any) -> list[Path]:
    _, means, stds, weights = outcome.population
    psi = None if outcome.population_rollouts is None else represent(method, outcome.population_rollouts.obs)
    current = plots.DensityPanel(epoch=outcome.epoch, env_steps=outcome.env_steps, means=means, stds=stds,
                                 weights=weights, psi=psi)
    written = [plots.population_density([current], out / f"epoch_{outcome.epoch:06d}_population.png",
                                        title=f"RSD on {cfg.env}: skill population P_z in ψ-space")]
    panels = [*_earlier_panels(run_path / POPULATION_FILE, outcome.epoch), current]
    if len(panels) > MAX_POPULATION_PANELS:
        keep = np.unique(np.linspace(0, len(panels) - 1, MAX_POPULATION_PANELS).round().astype(int))
        panels = [panels[i] for i in keep]
    written.append(plots.population_density(panels, out / "population.png",
                                            title=f"RSD on {cfg.env}: P_z over training"))
    metrics = run_path / METRICS_FILE
    if metrics.exists():
        frame = read_metrics(run_path)
        if {"regret_mean", "population_entropy"} <= set(frame.columns):
            frame = frame.filter(pl.col("epoch") < outcome.epoch)
            spread = (frame["regret_std"].cast(pl.Float64).fill_null(np.nan).to_numpy()
                      if "regret_std" in frame.columns else None)
            written.append(plots.regret_entropy(
                frame["env_steps"].to_numpy(), frame["regret_mean"].cast(pl.Float64).fill_null(np.nan).to_numpy(),
                frame["population_entropy"].cast(pl.Float64).fill_null(np.nan).to_numpy(),
                out / "regret_entropy.png", regret_std=spread, title=f"RSD on {cfg.env}: regret and P_z entropy"))
    return written


def _earlier_panels(path: Path, epoch: int) -> list[Any]:
    """Density panels (no trajectories) of the epochs before ``epoch`` recorded in population.parquet."""
    if not path.exists():
        return []
    frame = pl.read_parquet(path).filter(pl.col("epoch") < epoch)
    panels = []
    for (e,), rows in frame.sort("epoch", "member").group_by("epoch", maintain_order=True):
        panels.append(plots.DensityPanel(
            epoch=int(e), env_steps=int(rows["env_steps"][0]),
            means=np.array(rows["mean"].to_list(), np.float64), stds=np.array(rows["std"].to_list(), np.float64),
            weights=rows["weight"].to_numpy().astype(np.float64), psi=None))
    return panels
