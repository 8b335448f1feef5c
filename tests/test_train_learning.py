"""Learning: on pointmaze-large at the cpu preset, RSD and METRA cover clearly more of the maze than a
uniform-random-action policy within a short budget (CoverCoords, authors protocol, docs/reference.md §8.1:
100 trajectories of 300 steps, skills ~ U[-1, 1]^d, stochastic actions).

"Reach within the budget" is read as: the best of the periodic evaluations (every 10 epochs) in the second
half of the budget. One evaluation of a given policy scatters by several cells (the same RSD training read 29
or 39 after 60 epochs under two evaluation seeds) and coverage is not monotone in the epoch, so a single
evaluation at the last epoch would test the evaluation's luck more than the learning; the first half is left
out because an untrained network policy already moves more coherently than uniform-random actions (one RSD
run covered 38 cells at epoch 10, then 18 at epoch 20).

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
BUDGET = {("rsd", "fp32"): 80, ("rsd", "bf16"): 80, ("metra", "fp32"): 40, ("metra", "bf16"): 40}
EVAL_EVERY = 10
#: CoverCoords at epochs 10, 20, … of these exact runs when the test was written (for the record; not asserted).
#: bf16 runs RSD's and METRA's φ in bf16 through the paired forward (`bf16_paired_phi`, on by default).
LEARNED = {
    ("rsd", "fp32"): [19, 26, 28, 44, 40, 41, 44, 43],
    ("rsd", "bf16"): [25, 32, 32, 46, 53, 44, 47, 44],
    ("metra", "fp32"): [36, 48, 42, 39],
    ("metra", "bf16"): [36, 31, 31, 35],
}
#: What this single-seed check is, and is not. Each assertion is a regression check of one exact run: on this
#: machine it is deterministic, but RSD's coverage after 80 cpu-preset epochs varies more between seeds than
#: between precisions, and any change of rounding starts another trajectory. Measured for RSD (1 torch thread,
#: mean CoverCoords of epochs 50-80): seeds 1 / 2 / 3 fp32 17.3 / 26.3 / 28.8, bf16 paired 17.8 / 32.0 / 25.8,
#: bf16 with φ in fp32 (the earlier default) 19.3 / 21.8 / 26.8 — seed 1 stays below the bar in every
#: precision. A numerically equivalent variant of the paired forward (same gradients to three digits, see
#: docs/precision.md) read [12, 9, 20, 32, 31, 26, 25, 31] for RSD bf16 on this seed (best 31, below the bar)
#: and [9, 17, 28, 39] for METRA bf16. Before the paired forward, RSD bf16 with φ in fp32 read
#: [18, 23, 27, 27, 28, 28, 24, 27] here. So a failure after a change of arithmetic calls for the multi-seed
#: comparison (README, "Training speed"), not for a new seed.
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
                      total_env_steps=epochs * 4800, eval_every=EVAL_EVERY, checkpoint_every=epochs, seed=0)
    run = train(cfg)
    curve = pl.read_parquet(run / "metrics.parquet").select("epoch", "eval_cover_coords_authors").drop_nulls()
    assert curve.height == epochs // EVAL_EVERY
    late = curve.filter(pl.col("epoch") >= epochs // 2)
    learned = int(late["eval_cover_coords_authors"].max())
    print(f"{method} {precision}: CoverCoords {curve.rows()} (best of the second half {learned}) "
          f"in {epochs} epochs vs random {random_cover}")
    assert learned >= MARGIN * random_cover, (curve.rows(), random_cover)
