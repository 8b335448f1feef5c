"""The regret/coverage diagnostic: does a population member's regret predict the new cells its skills add?

Spearman's ρ per stage (``regret_coverage_corr`` in metrics.parquet at stage boundaries), measured from the
generator's own stream so that it never changes what RSD does."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
import torch
from _generator_cfg import make_cfg, place_members
from scipy import stats as scipy_stats

from rsd.methods.generator import SkillGenerator, rank_correlation
from rsd.training.trainer import train
from tests._tiny_train import tiny_config


@pytest.mark.parametrize("seed", range(5))
def test_rank_correlation_is_spearmans_rho_with_average_ranks_for_ties(seed):
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 4, 12).astype(float)  # ties on purpose
    y = x + rng.normal(0, 1.0, 12)
    assert rank_correlation(x, y) == pytest.approx(scipy_stats.spearmanr(x, y).statistic, abs=1e-12)


def test_rank_correlation_is_nan_where_undefined():
    assert math.isnan(rank_correlation(np.array([1.0, 2.0]), np.array([3.0, 4.0])))
    assert math.isnan(rank_correlation(np.ones(5), np.arange(5.0)))
    assert rank_correlation(np.arange(5.0), -np.arange(5.0)) == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="same length"):
        rank_correlation(np.arange(3.0), np.arange(4.0))


def test_each_skill_is_credited_to_the_member_that_most_likely_drew_it():
    gen = SkillGenerator(make_cfg(dedup_threshold=0.0), 2, seed=1, device="cpu")
    left, right = place_members(gen, [[-0.7, 0.0], [0.7, 0.0]], sigma=0.05)
    skills = np.array([[-0.69, 0.01], [0.71, -0.02], [0.0, 0.0], [1.0, 0.0]], dtype=np.float32)
    members = gen.member_of(skills)
    assert members[0] == left and members[1] == right
    assert members[2] == 0  # the initial member, N(0, 0.3) before tanh
    assert members[3] in (0, left, right)  # on the cube's face, where atanh is infinite: still credited


def drive(gen, epochs, regret, cells_of):
    """Run the generator as the trainer does, with new cells per trajectory given by ``cells_of(skills)``."""
    corrs = []
    for epoch in range(epochs):
        skills, info, ended = gen.select_skills(epoch >= 3, regret)
        if ended:
            corrs.append(gen.regret_coverage_diagnostic(regret))
        gen.record_new_cells(skills, cells_of(skills))
        gen.record_final_states(np.tanh(skills))
    return corrs


def test_the_correlation_is_plus_one_when_the_members_with_more_regret_add_more_cells():
    gen = SkillGenerator(make_cfg(dedup_threshold=0.0, population_size=10, gen_steps=2), 2, seed=3, device="cpu")
    place_members(gen, [[-0.8, 0.0], [-0.3, 0.0], [0.3, 0.0], [0.8, 0.0]], sigma=0.05)
    first = lambda z: z[:, 0]  # noqa: E731  (regret grows with the first coordinate)
    corrs = drive(gen, 3 + 3 * 5 * 3, first, cells_of=lambda s: np.round(10 * (s[:, 0] + 1)))
    assert math.isnan(corrs[0])  # no measurement before the first boundary
    later = [c for c in corrs[1:] if not math.isnan(c)]
    assert later and all(c > 0.9 for c in later)
    reversed_gen = SkillGenerator(make_cfg(dedup_threshold=0.0, population_size=10, gen_steps=2), 2, seed=3,
                                  device="cpu")
    place_members(reversed_gen, [[-0.8, 0.0], [-0.3, 0.0], [0.3, 0.0], [0.8, 0.0]], sigma=0.05)
    corrs = drive(reversed_gen, 3 + 3 * 5 * 3, first, cells_of=lambda s: np.round(10 * (1 - s[:, 0])))
    assert all(c < -0.9 for c in corrs[1:] if not math.isnan(c))


def test_the_diagnostic_leaves_the_generators_choices_and_torchs_stream_unchanged():
    cfg = make_cfg(dedup_threshold=0.0, population_size=5, gen_steps=3)
    a, b = (SkillGenerator(cfg, 2, seed=7, device="cpu") for _ in range(2))
    regret = lambda z: z[:, 0] + 0.1 * torch.randn(z.shape[0])  # noqa: E731  (draws from torch's stream)
    torch.manual_seed(0)
    with_diag = []
    for epoch in range(30):
        skills, _, ended = a.select_skills(epoch >= 3, regret)
        if ended:
            a.regret_coverage_diagnostic(regret)
        a.record_new_cells(skills, np.ones(len(skills)))
        a.record_final_states(np.tanh(skills))
        with_diag.append(skills)
    after_a = torch.rand(3)
    torch.manual_seed(0)
    for epoch in range(30):
        skills, _, _ = b.select_skills(epoch >= 3, regret)
        b.record_final_states(np.tanh(skills))
        np.testing.assert_array_equal(skills, with_diag[epoch])
    assert torch.equal(after_a, torch.rand(3))


def test_a_tiny_rsd_run_logs_the_correlation_at_boundaries_and_trains_as_without_it(tmp_path, monkeypatch):
    real = SkillGenerator.regret_coverage_diagnostic
    calls = []

    def measured(self, regret):
        calls.append(self.stage_epoch)
        real(self, regret)  # the real measurement runs (its side effects are what is checked below) ...
        return 0.5  # ... and a marker value stands in for its result: 50-step tiny paths add no new cells

    monkeypatch.setattr(SkillGenerator, "regret_coverage_diagnostic", measured)
    run = train(tiny_config(tmp_path / "with", "rsd", epochs=24, population_size=6, dedup_threshold=0.0))
    m = pl.read_parquet(run / "metrics.parquet")
    boundaries = m.filter(pl.col("stage_boundary") == 1.0)
    assert boundaries.height >= 3 and len(calls) == boundaries.height
    assert all(c == 1 for c in calls)  # right after select_skills closed the stage and drew the new one's skills
    assert (boundaries["regret_coverage_corr"] == 0.5).all()
    assert m.filter(pl.col("stage_boundary") != 1.0)["regret_coverage_corr"].is_null().all()

    monkeypatch.setattr(SkillGenerator, "regret_coverage_diagnostic", lambda self, regret: math.nan)
    plain = train(tiny_config(tmp_path / "without", "rsd", epochs=24, population_size=6, dedup_threshold=0.0))
    other = pl.read_parquet(plain / "metrics.parquet")
    keep = [c for c in m.columns if not c.startswith(("time_", "wall_time", "regret_coverage"))]
    assert m.select(keep).equals(other.select(keep))


def test_a_generator_state_saved_before_the_diagnostic_existed_still_loads():
    cfg = make_cfg(dedup_threshold=0.0, population_size=5, gen_steps=2)
    gen = SkillGenerator(cfg, 2, seed=2, device="cpu")
    drive(gen, 12, lambda z: z[:, 0], cells_of=lambda s: np.ones(len(s)))
    state = gen.state_dict()
    del state["diagnostic"]
    fresh = SkillGenerator(cfg, 2, seed=2, device="cpu")
    fresh.load_state_dict(state)
    assert fresh.population_members()[0][0] == gen.population_members()[0][0]
    bad = gen.state_dict()
    bad["diagnostic"] = {"torch_rng": "x"}
    with pytest.raises(ValueError, match="bad state 'diagnostic'"):
        fresh.load_state_dict(bad)
