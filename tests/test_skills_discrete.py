"""Discrete (one-hot) skills: the priors, METRA's zero-centred inner product (METRA, LSD and RSD), DIAYN's
categorical discriminator, and RSD's softmax skill generator."""

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from _train_cfg import OBS_DIM, make_cfg, random_batch

from rsd.methods import RSDDiscrete, make_method
from rsd.methods.base import one_hot_skills, zero_centred
from rsd.methods.discrete_generator import DiscreteSkillGenerator
from rsd.methods.metra import inner_product_reward

D = 4


def one_hot_batch(seed=0, n=32):
    batch = random_batch(n=n, skill_dim=D, seed=seed)
    index = torch.as_tensor(np.random.default_rng(seed).integers(0, D, n))
    return dataclasses.replace(batch, skills=F.one_hot(index, D).float())


def test_one_hot_prior_covers_every_skill_uniformly():
    z = one_hot_skills(4000, D, np.random.default_rng(0))
    assert z.dtype == np.float32 and set(np.unique(z)) == {0.0, 1.0} and (z.sum(axis=1) == 1).all()
    counts = z.sum(axis=0)
    assert counts.min() > 900 and counts.max() < 1100


def test_zero_centred_one_hot_is_metras_mask():
    z = torch.eye(D)
    m = zero_centred(z)
    torch.testing.assert_close(m, (torch.eye(D) - 1 / D) * D / (D - 1))
    torch.testing.assert_close(m.sum(dim=1), torch.zeros(D), atol=1e-6, rtol=0)
    torch.testing.assert_close(m.diagonal(), torch.ones(D))


@pytest.mark.parametrize("method", ["metra", "lsd", "rsd"])
def test_inner_product_methods_reward_with_the_zero_centred_skill(method):
    torch.manual_seed(0)
    cfg = make_cfg(method=method, skill_type="discrete")
    m = make_method(method, cfg, OBS_DIM, 2, D, "cpu")
    m.encoder.eval()  # LSD: no power iteration between the two forwards compared
    batch = one_hot_batch()
    with torch.no_grad():
        phi_s, phi_next = m.encoder.mean(batch.obs), m.encoder.mean(batch.next_obs)
    expected = inner_product_reward(phi_s, phi_next, zero_centred(batch.skills))
    torch.testing.assert_close(m.rewards(batch), expected, rtol=1e-5, atol=1e-5)
    prior = m.prior_skills(8, np.random.default_rng(0))
    assert (prior.sum(axis=1) == 1).all() and set(np.unique(prior)) == {0.0, 1.0}


def test_discrete_rsd_is_metras_discrete_objective():
    cfg = make_cfg(method="rsd", skill_type="discrete")
    assert isinstance(make_method("rsd", cfg, OBS_DIM, 2, D, "cpu"), RSDDiscrete)
    assert type(make_method("rsd", make_cfg(method="rsd"), OBS_DIM, 2, D, "cpu")).__name__ == "RSD"


def test_discrete_diayn_reward_is_minus_cross_entropy_of_the_logits():
    torch.manual_seed(0)
    m = make_method("diayn", make_cfg(method="diayn", skill_type="discrete"), OBS_DIM, 2, D, "cpu")
    batch = one_hot_batch()
    with torch.no_grad():
        logits = m.encoder.mean(batch.next_obs)
    expected = torch.log_softmax(logits, dim=-1)[torch.arange(32), batch.skills.argmax(dim=1)]
    torch.testing.assert_close(m.rewards(batch), expected, rtol=1e-5, atol=1e-5)
    before = -m.rewards(batch).mean()
    for _ in range(30):
        m.update_representation(batch)
    assert -m.rewards(batch).mean() < before  # the discriminator learns to tell the skills apart


# ---------------------------------------------------------------- the discrete generator


def gen_cfg(**kw):
    base = dict(trajectories_per_epoch=16, stage_repeat=2, gen_steps=100, gen_lr=3e-2, gen_grad_clip=3.0)
    return type("Cfg", (), base | kw)()


def favour(skill):
    """Regret and value that are high for ``skill`` only."""
    def regret(z):
        hit = z[:, skill]
        return hit, hit
    return regret


def test_uniform_before_the_buffer_is_ready_then_a_stage_every_stage_repeat_epochs():
    gen = DiscreteSkillGenerator(gen_cfg(), D, seed=0, device="cpu")
    skills, info, ended = gen.select_skills(False, None)
    assert skills.shape == (16, D) and not ended and info["stage_boundary"] == 0.0
    ends = [gen.select_skills(True, favour(1)).stage_ended for _ in range(7)]
    assert ends == [False, False, True, False, True, False, True]  # after 2 epochs of sampling, every 2


def test_reinforce_moves_probability_to_high_regret_and_value_skills():
    gen = DiscreteSkillGenerator(gen_cfg(), D, seed=0, device="cpu")
    for _ in range(3):
        gen.select_skills(True, favour(2))
    p = gen.probabilities()
    assert p.argmax() == 2 and p[2] > 1.5 / D
    # tanh-bounded logits: at most e² between two skills
    assert p.max() / p.min() <= np.exp(2.0) + 1e-9
    drawn = np.concatenate([gen.select_skills(True, favour(2)).skills for _ in range(20)])
    assert drawn.sum(axis=0).argmax() == 2


def test_every_stage_restarts_from_uniform():
    gen = DiscreteSkillGenerator(gen_cfg(gen_steps=50), D, seed=0, device="cpu")
    for _ in range(3):
        gen.select_skills(True, favour(0))
    assert gen.probabilities().argmax() == 0
    for _ in range(2):
        gen.select_skills(True, favour(3))
    assert gen.probabilities().argmax() == 3  # not carried over from the last stage


def test_state_dict_resumes_the_same_draws():
    a = DiscreteSkillGenerator(gen_cfg(), D, seed=5, device="cpu")
    for _ in range(4):
        a.select_skills(True, favour(1))
    b = DiscreteSkillGenerator(gen_cfg(), D, seed=99, device="cpu")
    b.load_state_dict(a.state_dict())
    for _ in range(5):
        sa, sb = a.select_skills(True, favour(1)), b.select_skills(True, favour(1))
        np.testing.assert_array_equal(sa.skills, sb.skills)
        assert sa.stage_ended == sb.stage_ended
    np.testing.assert_array_equal(a.probabilities(), b.probabilities())


def test_bad_regret_and_bad_state_are_refused():
    gen = DiscreteSkillGenerator(gen_cfg(stage_repeat=1), D, seed=0, device="cpu")
    gen.select_skills(True, favour(0))
    with pytest.raises(ValueError, match="non-finite"):
        gen.select_skills(True, lambda z: (torch.full((16,), float("nan")), torch.zeros(16)))
    with pytest.raises(ValueError, match="skill_dim"):
        DiscreteSkillGenerator(gen_cfg(), 3, seed=0, device="cpu").load_state_dict(gen.state_dict())
    with pytest.raises(ValueError, match=">= 2"):
        DiscreteSkillGenerator(gen_cfg(), 1, seed=0, device="cpu")
