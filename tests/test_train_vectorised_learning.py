"""Learning with seeds trained together: METRA's seeds 0-2 in one process (N = 3) learn their skill objective,
in the band of the same seeds trained one by one.

Measured on a 2-core x86 machine (2 cores, 1 torch thread, cpu preset, pointmaze-large, 20 epochs): the
mean ``reward_mean`` of epochs 10-19 was 0.173 / 0.091 / 0.164 for seeds 0-2 trained as single runs and
0.159 / 0.107 / 0.136 trained together; CoverCoords at epoch 20 was 38 / 34 / 72 and 48 / 25 / 27. The floor
is about half the weakest seed of either kind. With the reward's sign flipped, METRA's reward is negative
(tests/test_train_learning.py), so the floor fails a learner that does not learn. Coverage at 20 epochs
scatters too widely between seeds to bound: it is recorded in the output, not asserted.
"""

from __future__ import annotations

import dataclasses

import polars as pl
import pytest

from rsd.config import make_config
from rsd.training.vectorised import train_seeds

EPOCHS = 20
REWARD_FLOOR = 0.05


@pytest.mark.slow
def test_metra_seeds_trained_together_learn_their_skill_objective(tmp_path):
    cfg = make_config("cpu", "metra", "pointmaze-large", out=str(tmp_path / "runs"), total_env_steps=EPOCHS * 4800,
                      eval_every=EPOCHS, checkpoint_every=EPOCHS, torch_threads=1)
    runs = train_seeds([dataclasses.replace(cfg, seed=s) for s in (0, 1, 2)], report=lambda line: None)
    lines, failures = [], []
    for seed, run in enumerate(runs):
        frame = pl.read_parquet(run / "metrics.parquet")
        assert frame["epoch"].to_list() == list(range(1, EPOCHS + 1))
        reward = float(frame.filter(pl.col("epoch") > EPOCHS - 10)["reward_mean"].mean())
        cover = frame["eval_cover_coords_authors"].drop_nulls().to_list()
        lines.append(f"seed {seed}: reward {reward:.4f}, CoverCoords {cover}")
        if reward <= REWARD_FLOOR:
            failures.append(f"seed {seed}: mean reward of the last 10 epochs {reward:.4f} <= {REWARD_FLOOR}")
    print("\n".join(lines))
    assert not failures, "\n".join(failures + lines)
