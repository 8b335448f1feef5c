"""Every method end to end on a random batch: representation step, rewards, SAC update (fp32 and bf16)."""

import dataclasses

import numpy as np
import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg, random_batch

from rsd.methods import METHODS, make_method
from rsd.sac import SAC


def build(name, **over):
    torch.manual_seed(0)
    cfg = make_cfg(method=name, dads_alt_skills=10, **over)
    return make_method(name, cfg, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu"), SAC(
        cfg, OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu"
    )


def snapshot(modules):
    return [p.detach().clone() for m in modules for p in m.parameters()]


def changed(before, modules):
    after = [p for m in modules for p in m.parameters()]
    return any(not torch.equal(a, b) for a, b in zip(before, after))


def trained_modules(method):
    return [method.skill_dynamics] if method.name == "dads" else [method.encoder.mean_net]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("name", METHODS)
def test_one_gradient_step_changes_parameters(name, precision):
    method, sac = build(name, precision=precision)
    batch = random_batch(seed=1)
    rep_before = snapshot(trained_modules(method))
    policy_before, q_before, target_before = snapshot([sac.policy]), snapshot([sac.q]), snapshot([sac.q_target])
    alpha_before = sac.log_alpha.item()

    rep_metrics = method.update_representation(batch)
    rewards = method.rewards(batch)
    sac_metrics = sac.update(batch, rewards)

    assert rewards.shape == (32,) and rewards.dtype == torch.float32 and torch.isfinite(rewards).all()
    assert not rewards.requires_grad
    assert changed(rep_before, trained_modules(method))
    assert changed(policy_before, [sac.policy])
    assert changed(q_before, [sac.q])
    assert changed(target_before, [sac.q_target])
    assert sac.log_alpha.item() != alpha_before
    for metrics in (rep_metrics, sac_metrics):
        assert metrics and all(type(v) is float and np.isfinite(v) for v in metrics.values())
    rep = method.represent(batch.obs)
    assert rep.shape == (32, SKILL_DIM) and rep.dtype == torch.float32 and not rep.requires_grad


@pytest.mark.parametrize("name", METHODS)
def test_prior_skills(name):
    method, _ = build(name)
    z = method.prior_skills(4000, np.random.default_rng(0))
    assert z.shape == (4000, SKILL_DIM) and z.dtype == np.float32
    if name in ("rsd", "metra", "lsd"):
        np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)
    else:
        assert abs(z.mean()) < 0.05 and abs(z.std() - 1) < 0.05
    again = method.prior_skills(4000, np.random.default_rng(0))
    assert np.array_equal(z, again)


@pytest.mark.parametrize("name", METHODS)
def test_non_finite_batch_raises_naming_the_representation_loss(name):
    method, _ = build(name)
    batch = random_batch(seed=2)
    obs = batch.obs.clone()
    obs[0, 0] = float("nan")
    loss = "skill_dynamics" if name == "dads" else "phi"
    with pytest.raises(FloatingPointError, match=f"non-finite {loss} loss"):
        method.update_representation(dataclasses.replace(batch, obs=obs, next_obs=obs + 0.1))


@pytest.mark.parametrize("name", METHODS)
def test_gradient_clipping_on_every_rsd_update_and_no_baseline_update(name, monkeypatch):
    calls = []
    original = torch.nn.utils.clip_grad_norm_

    def spy(params, max_norm, *args, **kwargs):
        calls.append(max_norm)
        return original(params, max_norm, *args, **kwargs)

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    method, sac = build(name)
    batch = random_batch(seed=3)
    method.update_representation(batch)
    sac.update(batch, method.rewards(batch))
    if name == "rsd":
        assert calls == [3.0] * 5  # φ, log λ, Q, π, log α
    else:
        assert calls == []


def test_make_method_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown method 'sac'"):
        make_method("sac", make_cfg(), OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    assert METHODS == ("rsd", "metra", "lsd", "diayn", "dads")
