"""Learning: on pointmaze-large at the cpu preset, METRA and RSD learn their skill objective on every seed, and
METRA's skills cover clearly more of the maze than a uniform-random-action policy (CoverCoords, authors
protocol, docs/reference.md §8.1: 100 trajectories of 300 steps, skills ~ U[-1, 1]^d, stochastic actions).

What is asserted, and why (every number measured on a 2-core x86 machine: 2 cores, 1 torch thread per run,
two runs at a time; the runs of this test are those runs):

* **The skill objective, every seed.** The mean intrinsic reward of the last 10 epochs (``reward_mean``, the
  reward SAC maximises: (φ(s′)−φ(s))·z for METRA, its ψ counterpart for RSD) must exceed ``REWARD_FLOOR``.
  Measured over seeds 0-3 at epochs 31-40 (fp32): METRA 0.246 / 0.216 / 0.246 / 0.251 (floor 0.1), RSD 0.074 /
  0.074 / 0.066 / 0.081 (floor 0.03). With the reward's sign flipped in the trainer (a deliberately broken
  learner, run by hand) it is negative on every seed: METRA -0.030 / -0.010, RSD -0.003 / -0.0003.
* **bf16 trains 20 epochs**, not 40: on a CPU without bf16 arithmetic (an AVX2-only AMD EPYC) bf16 is emulated
  and a bf16 run of 20 epochs took 1,392-2,067 s beside another run, against ~70 s in fp32. Its floors, for
  epochs 11-20, were measured on that CPU, seeds 0 / 1 in bf16 and 0-3 in fp32 (fp32 for scale; the band is
  the same): METRA bf16 0.136 / 0.136, fp32 0.099 / 0.092 / 0.147 / 0.133 (floor 0.05, about half the weakest);
  RSD bf16 0.018 / 0.039, fp32 0.020 / 0.026 / 0.052 / 0.036 (floor 0.008, under half the weakest, and above the
  sign-flipped learner's values). A floor on a mean reward, not an exact value, holds on any CPU: rounding
  changes a trajectory, not whether the objective is learned.
* **METRA's coverage, every fp32 seed.** The best CoverCoords of the evaluations in the second half (epochs 20, 30,
  40; before epochs were counted from 1 in metrics.parquet this selection held epochs 30 and 40 only) must reach ``MARGIN`` × the random policy's. Measured, seeds 0-3: 39 / 47 / 57 / 39 against a bar of 32.2
  (random: 23 cells). One evaluation scatters by several cells and coverage is not monotone in the epoch, so
  the best of the second half is tested rather than the last evaluation.
* **RSD's coverage is recorded, not asserted.** At the cpu preset RSD's coverage within a CI budget is not yet
  clearly above random on every seed (second-half best at 40 epochs, seeds 0-3: 28 / 23 / 30 / 38; at 80 epochs
  32 / 22 / 40 / 52), so a coverage bar would fail by seed luck, not because something broke. That RSD explores
  more than METRA at this scale is an open research question, not a regression test.
* **Coverage alone would not catch a broken learner**: the sign-flipped METRA above still covered 41 (seed 0)
  and 28 (seed 1) cells — a policy trained against its skills still moves coherently. The reward floor is what
  fails it.

Earlier, this test asserted the coverage of one seed per case, which held only where the CPU's kernels round
exactly as on the machine that recorded it. ``RECORDED`` keeps those exact curves for reference.
"""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from rsd.cli.smoke import UniformRandomPolicy
from rsd.config import make_config
from rsd.evaluation.cover import cover_coords
from rsd.storage.runlog import RunDir
from rsd.sweep import SweepRun, run_local
from rsd.envs.collect import Collector

#: Epochs per precision. bf16 trains 20: on a CPU without bf16 arithmetic it is emulated (~12x slower than fp32,
#: docs/precision.md), and 40 bf16 epochs took 32 of CI's minutes there.
EPOCHS = {"fp32": 40, "bf16": 20}
EVAL_EVERY = 10
SEEDS = (0, 1, 2)
#: (method, precision) → the seeds trained; bf16 runs one seed per method to keep CI's time in bounds. The bf16
#: runs come first so that the two longest runs share the cores and the fp32 runs follow.
CASES = {("metra", "bf16"): (0,), ("rsd", "bf16"): (0,), ("metra", "fp32"): SEEDS, ("rsd", "fp32"): SEEDS}
#: mean reward_mean of the last 10 epochs that every seed must exceed (about half the weakest measured seed)
REWARD_FLOOR = {("metra", "fp32"): 0.1, ("rsd", "fp32"): 0.03, ("metra", "bf16"): 0.05,
               ("rsd", "bf16"): 0.008}
#: "clearly above random": at least 40 % more cells than the uniform-random policy
MARGIN = 1.4
#: Single-seed CoverCoords at epochs 10, 20, … recorded when the test checked one exact run per case (2 torch
#: threads, seed 0, 80 epochs for RSD). Not asserted: another CPU or library version rounds differently and
#: starts another trajectory (RSD fp32 seed 0 with 1 thread here read [11, 15, 23, 28, 28, 28, 32, 31]).
RECORDED = {
    ("rsd", "fp32"): [19, 26, 28, 44, 40, 41, 44, 43],
    ("rsd", "bf16"): [25, 32, 32, 46, 53, 44, 47, 44],
    ("metra", "fp32"): [36, 48, 42, 39],
    ("metra", "bf16"): [36, 31, 31, 35],
}


@pytest.fixture(scope="module")
def random_cover() -> int:
    with Collector.make("pointmaze-large", 16, seed=123) as collector:
        return cover_coords(collector, UniformRandomPolicy(2, seed=0), 2, seed=123).cover_coords


def test_random_policy_reference(random_cover):
    assert 15 <= random_cover <= 35, random_cover


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[tuple[str, str, int], Path]:
    """Every (method, precision, seed) run, two at a time with one torch thread each."""
    out = tmp_path_factory.mktemp("learning")
    runs = [SweepRun(make_config("cpu", method, "pointmaze-large", out=str(out), precision=precision,
                                 total_env_steps=EPOCHS[precision] * 4800, eval_every=EVAL_EVERY,
                                 checkpoint_every=EPOCHS[precision], torch_threads=1, seed=seed))
            for (method, precision), seeds in CASES.items() for seed in seeds]
    folders = {}
    for result in run_local(runs, jobs=2):
        assert result.status == "ok" and result.run_dir is not None, result.line()
        cfg = RunDir.open(result.run_dir).config
        folders[(cfg.method, cfg.precision, cfg.seed)] = Path(result.run_dir)
    return folders


def _curves(run: Path, epochs: int) -> tuple[list[tuple[int, float]], float]:
    frame = pl.read_parquet(run / "metrics.parquet")
    assert frame["epoch"].to_list() == list(range(1, epochs + 1))
    cover = frame.select("epoch", "eval_cover_coords_authors").drop_nulls().rows()
    reward = float(frame.filter(pl.col("epoch") > epochs - 10)["reward_mean"].mean())
    return cover, reward


@pytest.mark.slow
@pytest.mark.parametrize("method, precision", list(CASES))
def test_learns_its_skill_objective_on_every_seed(trained, random_cover, method, precision):
    lines, failures = [], []
    epochs, floor = EPOCHS[precision], REWARD_FLOOR[(method, precision)]
    for seed in CASES[(method, precision)]:
        cover, reward = _curves(trained[(method, precision, seed)], epochs)
        assert [epoch for epoch, _ in cover] == list(range(EVAL_EVERY, epochs + 1, EVAL_EVERY))
        best_late = max(c for epoch, c in cover if epoch >= epochs // 2)
        lines.append(f"seed {seed}: reward {reward:.4f}, CoverCoords {[int(c) for _, c in cover]} "
                     f"(best of the second half {best_late:g}, random {random_cover})")
        if reward <= floor:
            failures.append(f"seed {seed}: mean reward of the last 10 epochs {reward:.4f} <= {floor}")
        if method == "metra" and precision == "fp32" and best_late < MARGIN * random_cover:
            failures.append(f"seed {seed}: best CoverCoords of the second half {best_late:g} < "
                            f"{MARGIN} x random ({random_cover})")
    print(f"{method} {precision}:\n  " + "\n  ".join(lines))
    assert not failures, "\n".join(failures + lines)
