"""Learning: on pointmaze-large at the cpu preset, RSD and METRA cover clearly more of the maze than a
uniform-random-action policy within a short budget (CoverCoords, authors protocol, SPEC §8.1:
100 trajectories of 300 steps, skills ~ U[-1, 1]^d, stochastic actions).

Measured on the development machine (2 cores, torch's default threads, seed 0): the uniform-random
policy covers 23 of the 88 cells; see LEARNED below for what each run reached when this test was
written. RSD's regret-aware generator needs a few stages before its skills spread (its coverage dips
below random around epoch 20 and climbs after), so its budget is longer than METRA's.
"""

from __future__ import annotations

import polars as pl
import pytest

from rsd.collect import Collector
from rsd.config import make_config
from rsd.evaluate import cover_coords
from rsd.smoke import UniformRandomPolicy
from rsd.trainer import train

#: (method, precision) -> epochs of 4,800 env steps
BUDGET = {("rsd", "fp32"): 60, ("rsd", "bf16"): 60, ("metra", "fp32"): 40, ("metra", "bf16"): 40}
#: CoverCoords these exact runs reached when the test was written (for the record; not asserted).
#: RSD bf16: 39 after 60 epochs with the evaluation seeds of rsd.eval_run (14 @ 20, 24 @ 40); with the
#: earlier evaluation seeds the same training reached 29 — one evaluation's spread is that large.
LEARNED = {("rsd", "fp32"): 43, ("rsd", "bf16"): 39, ("metra", "fp32"): 39, ("metra", "bf16"): 34}
#: "clearly above": at least 40 % more cells than the random policy
MARGIN = 1.4


@pytest.fixture(scope="module")
def random_cover() -> int:
    with Collector.make("pointmaze-large", 16, seed=123) as collector:
        return cover_coords(collector, UniformRandomPolicy(2, seed=0), 2, seed=123).cover_coords


def test_random_policy_reference(random_cover):
    assert 15 <= random_cover <= 35, random_cover


@pytest.mark.slow
@pytest.mark.parametrize("method, precision", list(BUDGET))
def test_learns_to_cover_more_than_random(tmp_path, random_cover, method, precision):
    epochs = BUDGET[(method, precision)]
    cfg = make_config("cpu", method, "pointmaze-large", out=str(tmp_path), precision=precision,
                      total_env_steps=epochs * 4800, eval_every=epochs, checkpoint_every=epochs, seed=0)
    run = train(cfg)
    learned = int(pl.read_parquet(run / "metrics.parquet")["eval_cover_coords_authors"].drop_nulls()[-1])
    print(f"{method} {precision}: CoverCoords {learned} after {epochs} epochs vs random {random_cover}")
    assert learned >= MARGIN * random_cover, (learned, random_cover)
