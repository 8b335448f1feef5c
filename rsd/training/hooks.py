"""What the loop does when an epoch ends, as hooks it calls in order (Stable-Baselines3's callbacks are the model).

An epoch's gradient steps are done and their losses checked (``rsd.optim.metrics_to_host``); then
:func:`end_epoch` counts the epoch and runs :data:`EPOCH_END_HOOKS`, each a function of an :class:`EpochContext`:

    evaluate     when due (eval_every, and the last epoch): CoverCoords, zero-shot, the kitchen's tasks → eval.parquet
    pictures     with eval_pictures, the evaluation's pictures → pictures/
    log_row      the epoch's times, the metrics row → metrics.parquet (and TensorBoard)
    checkpoint   when due (checkpoint_every, and the last epoch), after the rows it counts are on disk

A user's callbacks (``rsd.train(cfg, callbacks=[...])``, :mod:`rsd.training.callbacks`) run after these, on the
same context, read-only. The order is the contract: an evaluation's numbers are in the row the log writes, the
row is on disk before the checkpoint that counts it, and a callback sees the finished epoch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from rsd.config import TrainConfig
from rsd.evaluation.run import EvalOutcome, EvalRequest, evaluate_agent
from rsd.evaluation.run import store as store_evaluation
from rsd.storage.runlog import MetricsLog, RunDir, TensorBoardLog


@runtime_checkable
class Trainer(Protocol):
    """What the hooks read and write of the run. rsd.training.trainer.Trainer has it: a test checks every member
    on a live trainer (tests/test_train_callbacks.py), so the two cannot drift apart."""

    cfg: TrainConfig
    run_dir: RunDir
    method: Any
    agent: Any
    generator: Any
    metrics: MetricsLog
    epoch: int
    env_steps: int
    wall_time: float
    wall_time_before: float
    last_cover: int | None
    last_eval_summary: str
    evaluated_now: bool

    def checkpoint(self) -> None: ...


@dataclass
class EpochContext:
    """The epoch that just ended, as the hooks see and complete it."""

    trainer: Trainer
    #: the epoch's metrics row, which the hooks complete (the evaluation's numbers, the times) before it is logged
    row: dict[str, float]
    #: the run's length in epochs
    epochs: int
    #: seconds of the epoch before its hooks, and since this process started training
    epoch_seconds: float
    wall_seconds: float
    tensorboard: TensorBoardLog | None
    #: when the hooks started (their time counts into the epoch's)
    started: float = field(default_factory=time.perf_counter)
    #: the evaluation, when this epoch ran one
    outcome: EvalOutcome | None = None
    checkpointed: bool = False

    @property
    def evaluation_due(self) -> bool:
        cfg, epoch = self.trainer.cfg, self.trainer.epoch
        return cfg.eval_every > 0 and (epoch % cfg.eval_every == 0 or epoch == self.epochs)

    @property
    def checkpoint_due(self) -> bool:
        epoch = self.trainer.epoch
        return epoch % self.trainer.cfg.checkpoint_every == 0 or epoch == self.epochs


def evaluate(ctx: EpochContext) -> None:
    """The periodic evaluation (`rsd.evaluation.run.evaluate_agent`): its rows go to eval.parquet (and
    population.parquet for RSD), its aggregates to the epoch's row. It runs inside a forked torch RNG on its own
    seeded envs, so evaluating (or not, or at another frequency) never changes training."""
    if not ctx.evaluation_due:
        return
    t = ctx.trainer
    cfg = t.cfg
    request = EvalRequest(protocols=[p.strip() for p in cfg.eval_protocols.split(",")],
                          zero_shot=cfg.eval_zero_shot, success_rule=cfg.eval_success_rule)
    outcome = evaluate_agent(cfg, t.method, t.agent, request, epoch=t.epoch, env_steps=t.env_steps,
                             generator=t.generator)
    store_evaluation(t.run_dir.path, cfg, outcome)
    ctx.outcome = outcome
    ctx.row.update({**outcome.metrics(), "time_eval": outcome.seconds})
    if outcome.covers:  # the kitchen has none (its score is the tasks completed); the checkpoint keeps it
        t.last_cover = outcome.covers[0].cover_coords
    t.last_eval_summary = outcome.summary()


def pictures(ctx: EpochContext) -> None:
    """With ``eval_pictures``, the evaluation's pictures (rsd.viz.pictures), drawn from its trajectories."""
    if ctx.outcome is None or not ctx.trainer.cfg.eval_pictures:
        return
    from rsd.viz.pictures import draw_evaluation  # matplotlib: only for runs that draw

    t = ctx.trainer
    draw_evaluation(t.run_dir.path, t.cfg, t.method, ctx.outcome)


def log_row(ctx: EpochContext) -> None:
    """The epoch's time (its hooks so far included) and wall time, then the row into the metrics table."""
    t = ctx.trainer
    spent = time.perf_counter() - ctx.started
    ctx.row["time_epoch"] = ctx.epoch_seconds + spent
    ctx.row["wall_time"] = t.wall_time = t.wall_time_before + ctx.wall_seconds + spent
    t.metrics.append(ctx.row, write=False)
    if ctx.tensorboard is not None:
        ctx.tensorboard.log(ctx.row, t.env_steps)


def checkpoint(ctx: EpochContext) -> None:
    """The checkpoint when due, after the metrics it counts are written (a checkpoint never points past the rows
    on disk); an evaluated epoch's rows are written too, so that `rsd analyze` sees a run in progress."""
    t = ctx.trainer
    if ctx.checkpoint_due:
        t.metrics.write()
        t.checkpoint()
        ctx.checkpointed = True
    elif ctx.outcome is not None:
        t.metrics.write()


#: The hooks every epoch ends with, in order (the module docstring says why this order).
EPOCH_END_HOOKS: tuple[Callable[[EpochContext], None], ...] = (evaluate, pictures, log_row, checkpoint)


def end_epoch(trainer: Trainer, row: dict[str, float], epochs: int, *, epoch_seconds: float, wall_seconds: float,
              tensorboard: TensorBoardLog | None) -> EpochContext:
    """Count the epoch, then run :data:`EPOCH_END_HOOKS` on it; the completed context."""
    trainer.epoch += 1
    ctx = EpochContext(trainer, row, epochs, epoch_seconds, wall_seconds, tensorboard)
    trainer.evaluated_now = ctx.evaluation_due
    for hook in EPOCH_END_HOOKS:
        hook(ctx)
    return ctx

