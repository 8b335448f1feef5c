"""Learning: on pointmaze-large at the cpu preset, RSD and METRA cover clearly more of the maze than a
uniform-random-action policy within a short budget (CoverCoords, authors protocol, SPEC §8.1).

Measured on the development machine (2 cores): the uniform-random policy covers RANDOM_COVER cells
(100 trajectories × 300 steps); see the README for the learned numbers.
"""

from __future__ import annotations

import polars as pl
import pytest

from rsd.collect import Collector
from rsd.config import make_config
from rsd.evaluate import cover_coords
from rsd.smoke import UniformRandomPolicy
from rsd.trainer import train

EPOCHS = 30
MARGIN = 2.0  # "clearly above": at least twice the random policy's cells


@pytest.fixture(scope="module")
def random_cover() -> int:
    with Collector.make("pointmaze-large", 16, seed=123) as collector:
        return cover_coords(collector, UniformRandomPolicy(2, seed=0), 2, seed=123).cover_coords


@pytest.mark.slow
@pytest.mark.parametrize("method, precision", [("rsd", "fp32"), ("metra", "fp32"), ("rsd", "bf16")])
def test_learns_to_cover_more_than_random(tmp_path, random_cover, method, precision):
    cfg = make_config("cpu", method, "pointmaze-large", out=str(tmp_path), precision=precision,
                      total_env_steps=EPOCHS * 4800, eval_every=EPOCHS, checkpoint_every=EPOCHS, seed=0)
    run = train(cfg)
    learned = int(pl.read_parquet(run / "metrics.parquet")["eval_cover_coords"].drop_nulls()[-1])
    print(f"{method} {precision}: CoverCoords {learned} after {EPOCHS} epochs vs random {random_cover}")
    assert learned >= MARGIN * random_cover
