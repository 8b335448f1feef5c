"""Two switches of RSD's generator beyond the authors' code: uniform skills mixed into P_z's draws
(``explore_uniform_fraction``) and the weight of the regret in the generator's loss (``gen_regret_weight``)."""

from __future__ import annotations

import numpy as np
import pytest
from _generator_cfg import first_coordinate, make_cfg, place_members

from rsd.config import ConfigError, make_config, validate
from rsd.methods.generator import SkillGenerator


@pytest.mark.parametrize("fraction, uniform_rows", [(0.0, 0), (0.25, 4), (0.5, 8), (1.0, 16)])
def test_the_last_rows_of_a_population_epoch_are_uniform(fraction, uniform_rows):
    gen = SkillGenerator(make_cfg(explore_uniform_fraction=fraction, min_weight_factor=0.0), 2, seed=1, device="cpu")
    assert gen.uniform_rows == uniform_rows
    # One narrow member far from the origin, and the initial member's weight scored to (almost) nothing.
    place_members(gen, [[0.9, 0.9]], sigma=0.1)
    gen.record_final_states(np.full((16, 2), 0.9, dtype=np.float32))
    skills = np.concatenate([gen.select_skills(True, first_coordinate)[0] for _ in range(4)]).reshape(4, 16, 2)
    near = np.linalg.norm(skills - 0.9, axis=-1) < 0.5
    assert near[:, : 16 - uniform_rows].all()  # P_z's draws
    if uniform_rows:
        tail = skills[:, 16 - uniform_rows :].reshape(-1, 2)
        assert tail.min() >= -1.0 and tail.max() <= 1.0
        assert (~near[:, 16 - uniform_rows :]).mean() > 0.5  # most uniform draws land far from the member
        assert tail.std(axis=0).min() > 0.4  # U[-1, 1] has std 0.58


def test_fraction_zero_draws_exactly_the_authors_skills():
    a = SkillGenerator(make_cfg(), 2, seed=4, device="cpu")
    b = SkillGenerator(make_cfg(explore_uniform_fraction=0.0), 2, seed=4, device="cpu")
    for gen in (a, b):
        place_members(gen, [[0.5, -0.5]], sigma=0.2)
    for _ in range(8):
        sa, sb = a.select_skills(True, first_coordinate)[0], b.select_skills(True, first_coordinate)[0]
        np.testing.assert_array_equal(sa, sb)
        a.record_final_states(sa)
        b.record_final_states(sb)


def test_uniform_rows_are_credited_to_no_member():
    gen = SkillGenerator(make_cfg(explore_uniform_fraction=0.5), 2, seed=2, device="cpu")
    gen._member_regret = {0: 1.0}  # as after a boundary's measurement
    skills = gen.select_skills(True, first_coordinate)[0]
    gen.record_new_cells(skills, np.arange(16, dtype=np.float64))
    count, cells = gen._member_cells[0]
    assert count == 8 and cells == sum(range(8))


def test_regret_weight_zero_leaves_a_generator_without_regularisers_where_it_started():
    def trained_mean(weight: float) -> float:
        cfg = make_cfg(gen_kl_weight=0.0, gen_conf_weight=0.0, gen_regret_weight=weight, stage_rule="fixed",
                       fixed_stage_epochs=1)
        gen = SkillGenerator(cfg, 2, seed=8, device="cpu")
        gen.select_skills(True, first_coordinate)
        gen.record_final_states(np.zeros((16, 2), dtype=np.float32))
        gen.select_skills(True, first_coordinate)  # the boundary: 100 steps toward a larger first coordinate
        return float(gen.generator_params()[0][0])

    assert trained_mean(1.0) > 0.5
    assert trained_mean(0.0) == 0.0  # no gradient at all: Adam leaves μ exactly where the reset put it


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"explore_uniform_fraction": 1.5}, "explore_uniform_fraction must lie in"),
        ({"explore_uniform_fraction": -0.1}, "explore_uniform_fraction must lie in"),
        ({"gen_regret_weight": -1.0}, "gen_regret_weight must be >= 0"),
    ],
)
def test_out_of_range_values_are_refused(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(make_config("cpu", "rsd", "pointmaze-large", **overrides), device_must_exist=False)


def test_the_switches_are_refused_with_discrete_skills():
    with pytest.raises(ConfigError, match="continuous generator only"):
        validate(make_config("cpu", "rsd", "kitchen", explore_uniform_fraction=0.5), device_must_exist=False)
    validate(make_config("cpu", "rsd", "kitchen"), device_must_exist=False)
