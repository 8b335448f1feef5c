"""DIAYN's discriminator loss/reward and DADS's skill-dynamics loss/reward (docs/reference.md §9.2, METRA's dads.py)."""

import math

import numpy as np
import torch
from _train_cfg import OBS_DIM, make_cfg, random_batch

from rsd.dists import unit_normal_log_prob
from rsd.methods.dads import DADS, dads_reward, masked_mean
from rsd.methods.diayn import DIAYN


def np_gauss_log_prob(x, mean, log_std):
    return (-0.5 * ((x - mean) / np.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)


def test_diayn_reward_is_log_q_of_z_given_next_state():
    torch.manual_seed(0)
    method = DIAYN(make_cfg(method="diayn"), OBS_DIM, 2, 3, "cpu")
    with torch.no_grad():
        method.encoder.std_net.output.bias[:] = torch.tensor([-0.5, 0.0, 0.5])  # a non-trivial std
    batch = random_batch(seed=1)
    with torch.no_grad():
        mean, log_std = method.encoder(batch.next_obs)
    expected = np_gauss_log_prob(batch.skills.double().numpy(), mean.double().numpy(), log_std.double().numpy())
    np.testing.assert_allclose(method.rewards(batch).numpy(), expected, rtol=1e-5)


def test_diayn_loss_is_minus_mean_log_q_and_trains_the_std_net():
    torch.manual_seed(0)
    method = DIAYN(make_cfg(method="diayn"), OBS_DIM, 2, 3, "cpu")
    batch = random_batch(seed=2)
    before = method.rewards(batch).mean().item()
    std_bias = method.encoder.std_net.output.bias.clone()
    metrics = method.update_representation(batch)
    assert math.isclose(metrics["loss_phi"], -before, rel_tol=1e-6)
    assert not torch.equal(std_bias, method.encoder.std_net.output.bias)


def test_diayn_log_q_improves_with_training():
    torch.manual_seed(0)
    method = DIAYN(make_cfg(method="diayn", lr_phi=1e-2), OBS_DIM, 2, 3, "cpu")
    batch = random_batch(seed=3)
    first = method.update_representation(batch)["loss_phi"]
    for _ in range(30):
        last = method.update_representation(batch)["loss_phi"]
    assert last < first


def test_dads_reward_formula_on_hand_made_log_probs():
    log_q = torch.tensor([0.0, -1.0, 2.0], dtype=torch.float64)
    alt = torch.tensor([[0.0, -1.0, 2.0], [-100.0, 0.0, 200.0]], dtype=torch.float64)  # L = 2
    ratio = np.clip(alt.numpy() - log_q.numpy()[None], -50, 50)
    expected = np.log(3) - np.log(1 + np.exp(ratio).sum(0))
    np.testing.assert_allclose(dads_reward(log_q, alt).numpy(), expected, rtol=1e-12)
    # column 2: ratios 0 and +198 → the latter clipped at 50
    assert math.isclose(expected[2], math.log(3) - math.log(2 + math.exp(50)), rel_tol=1e-12)


def test_dads_reward_is_log_l_plus_1_when_alternatives_are_hopeless():
    log_q = torch.zeros(4)
    alt = torch.full((10, 4), -1e4)
    np.testing.assert_allclose(dads_reward(log_q, alt).numpy(), math.log(11), rtol=1e-6)


def test_masked_mean_skips_terminal_transitions():
    values = torch.tensor([1.0, 2.0, 100.0, 3.0])
    dones = torch.tensor([0.0, 0.0, 1.0, 0.0])
    assert math.isclose(masked_mean(values, dones).item(), 2.0, rel_tol=1e-6)


def _dads(**over):
    torch.manual_seed(0)
    return DADS(make_cfg(method="dads", **over), OBS_DIM, 2, 3, "cpu")


def test_dads_loss_is_masked_mean_over_non_terminal_transitions_with_batch_statistics():
    method = _dads()
    batch = random_batch(seed=4, done_every=4)
    delta = batch.next_obs - batch.obs
    # Train-mode BatchNorm: batch statistics (biased variance), eps 1e-5.
    target = (delta - delta.mean(0)) / torch.sqrt(delta.var(0, unbiased=False) + 1e-5)
    obs_n = (batch.obs - batch.obs.mean(0)) / torch.sqrt(batch.obs.var(0, unbiased=False) + 1e-5)
    with torch.no_grad():
        pred = method.skill_dynamics(torch.cat([obs_n, batch.skills], 1))
    per = unit_normal_log_prob(target, pred)
    expected = -(per * (1 - batch.dones)).sum() / (1 - batch.dones).sum()
    metrics = method.update_representation(batch)
    assert math.isclose(metrics["loss_skill_dynamics"], expected.item(), rel_tol=1e-5)
    assert not math.isclose(metrics["loss_skill_dynamics"], -per.mean().item(), rel_tol=1e-3)


def test_dads_batchnorm_trains_only_during_its_update():
    method = _dads()
    batch = random_batch(seed=5)
    assert not method.input_norm.training and not method.target_norm.training
    mean0 = method.target_norm.running_mean.clone()
    method.rewards(batch)
    assert torch.equal(mean0, method.target_norm.running_mean)
    method.update_representation(batch)
    assert not method.input_norm.training and not method.target_norm.training
    delta = (batch.next_obs - batch.obs).mean(0)
    torch.testing.assert_close(method.target_norm.running_mean, 0.01 * delta, rtol=1e-5, atol=1e-7)
    assert method.target_norm.weight is None  # target non-affine
    assert not method.input_norm.weight.requires_grad
    assert torch.equal(method.input_norm.weight, torch.ones(OBS_DIM))


def test_dads_rewards_match_an_independent_computation():
    method = _dads(dads_alt_skills=7)
    batch = random_batch(seed=6)
    for i in range(3):
        method.update_representation(random_batch(seed=10 + i))
    torch.manual_seed(42)
    got = method.rewards(batch)
    torch.manual_seed(42)
    alt = torch.randn(7 * 32, 3)
    bn_in, bn_t = method.input_norm, method.target_norm
    obs_n = ((batch.obs - bn_in.running_mean) / torch.sqrt(bn_in.running_var + bn_in.eps)).double()
    tgt = ((batch.next_obs - batch.obs - bn_t.running_mean) / torch.sqrt(bn_t.running_var + bn_t.eps)).double()
    with torch.no_grad():
        mu = method.skill_dynamics(torch.cat([obs_n, batch.skills.double()], 1).float()).double()
        mu_alt = method.skill_dynamics(torch.cat([obs_n.repeat(7, 1), alt.double()], 1).float()).double()
    lp = (-0.5 * (tgt - mu) ** 2 - 0.5 * np.log(2 * np.pi)).sum(1).numpy()
    lp_alt = (-0.5 * (tgt.repeat(7, 1) - mu_alt) ** 2 - 0.5 * np.log(2 * np.pi)).sum(1).numpy().reshape(7, 32)
    expected = np.log(8) - np.log(1 + np.exp(np.clip(lp_alt - lp[None], -50, 50)).sum(0))
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-4, atol=1e-5)


def test_dads_reward_chunking_does_not_change_the_result(monkeypatch):
    import rsd.methods.dads as dads_module

    method = _dads(dads_alt_skills=9)
    batch = random_batch(seed=7)
    torch.manual_seed(1)
    whole = method.rewards(batch)
    monkeypatch.setattr(dads_module, "ALT_CHUNK_ROWS", 5)
    torch.manual_seed(1)
    chunked = method.rewards(batch)
    torch.testing.assert_close(whole, chunked, rtol=1e-6, atol=1e-6)
