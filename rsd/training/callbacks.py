"""Callbacks: your code at the end of every training epoch (``rsd.train(cfg, callbacks=[...])``), in the manner
of Stable-Baselines3's.

The loop ends an epoch in a fixed order (its losses already checked for non-finite values): the evaluation when
one is due, the metrics row logged, the checkpoint when one is due, then every callback in the order given. A
callback sees the epoch's row (what ``metrics.parquet`` holds for it) and may stop training: return ``False``
and the run stops after this epoch, with a checkpoint of it written, so that ``rsd train --resume`` continues it
later. A callback that raises stops the run with its error; the checkpoints written so far are kept.

Callbacks run in the training process and see only copies, so they cannot change what the run trains or
stores, and a run trained with callbacks resumes like any other (they are not recorded in the run folder).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType


@dataclass(frozen=True)
class EpochEnd:
    """What a callback is told when an epoch ends."""

    #: epochs trained so far (the row's ``epoch``, counted from 1)
    epoch: int
    #: the run's length in epochs
    epochs: int
    env_steps: int
    grad_steps: int
    #: the epoch's metrics row (read-only): losses, rewards, timings, and the evaluation's numbers when it ran
    row: Mapping[str, float]
    #: whether this epoch was evaluated (``eval_every``)
    evaluated: bool
    run_dir: Path


class Callback:
    """Subclass and override :meth:`on_epoch_end`; or pass any callable ``f(EpochEnd) -> bool | None``."""

    def on_epoch_end(self, epoch: EpochEnd) -> bool | None:
        """Called after each epoch; return ``False`` to stop training after it (None or True: go on)."""
        return None


class StopAtReward(Callback):
    """Stops the run once the mean intrinsic reward of an epoch (``reward_mean``) reaches ``threshold``: an
    example of early stopping."""

    def __init__(self, threshold: float) -> None:
        self.threshold = float(threshold)

    def on_epoch_end(self, epoch: EpochEnd) -> bool | None:
        reward = epoch.row.get("reward_mean")
        return None if reward is None or reward < self.threshold else False


CallbackLike = Callback | Callable[[EpochEnd], "bool | None"]


def check_callbacks(callbacks: Sequence[CallbackLike] | None) -> list[Callable[[EpochEnd], bool | None]]:
    """The callbacks as functions of an :class:`EpochEnd`; TypeError naming one that is neither a Callback nor
    callable."""
    out: list[Callable[[EpochEnd], bool | None]] = []
    for i, cb in enumerate(callbacks or ()):
        if isinstance(cb, Callback):
            out.append(cb.on_epoch_end)
        elif callable(cb):
            out.append(cb)
        else:
            raise TypeError(f"callbacks[{i}] must be an rsd.Callback or a callable taking an EpochEnd, got "
                            f"{type(cb).__name__}")
    return out


def epoch_end(epoch: int, epochs: int, env_steps: int, grad_steps: int, row: Mapping[str, float],
              evaluated: bool, run_dir: Path) -> EpochEnd:
    return EpochEnd(epoch, epochs, env_steps, grad_steps, MappingProxyType(dict(row)), evaluated, Path(run_dir))
