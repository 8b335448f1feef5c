"""One SAC iteration against an independent re-computation (docs/reference.md §6.2), V(z) (§7.6), clipping and NaN checks."""

import copy
import math

import numpy as np
import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg, random_batch

from rsd.optim import finalize_metrics
from rsd.sac import SAC, soft_target


def make_sac(seed=0, **over):
    torch.manual_seed(seed)
    return SAC(make_cfg(**over), OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu")


def np_tanh_log_prob(a, mean, log_std, u=None):
    if u is None:
        u = 0.5 * np.log((1 + 1e-6 + a) / (1 + 1e-6 - a))
    z = (u - mean) / np.exp(log_std)
    return (-0.5 * z**2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - a**2 + 1e-6)).sum(-1)


def d(x):
    return x.detach().double().numpy()


def test_soft_target_masks_terminal_transitions():
    r = torch.tensor([1.0, 2.0, 3.0])
    dones = torch.tensor([0.0, 1.0, 0.0])
    tq1, tq2 = torch.tensor([10.0, 100.0, -4.0]), torch.tensor([12.0, 50.0, -5.0])
    logp = torch.tensor([-1.0, -1.0, 2.0])
    got = soft_target(r, dones, tq1, tq2, logp, torch.tensor(0.5), 0.9).numpy()
    np.testing.assert_allclose(got, [1 + 0.9 * (10 + 0.5), 2.0, 3 + 0.9 * (-5 - 1.0)], rtol=1e-6)


def test_update_matches_manual_critic_actor_alpha_sequence():
    sac = make_sac(method="metra")  # no clipping, so the manual version needs none
    ref = copy.deepcopy(sac)
    batch = random_batch(seed=1)
    rewards = torch.randn(32)
    torch.manual_seed(7)
    metrics = sac.update(batch, rewards)

    torch.manual_seed(7)
    x = torch.cat([batch.obs, batch.skills], 1)
    xn = torch.cat([batch.next_obs, batch.skills], 1)
    alpha = math.exp(ref.log_alpha.item())
    # critic: y with the done mask and the min of the *target* Qs
    mean, log_std = ref.policy(xn)
    u = mean + torch.randn_like(mean) * log_std.exp()
    a_next = torch.tanh(u)
    logp_next = np_tanh_log_prob(d(a_next), d(mean), d(log_std), d(u))
    tq1, tq2 = ref.q_target(xn, a_next)
    y = d(rewards) + (1 - d(batch.dones)) * 0.99 * (np.minimum(d(tq1), d(tq2)) - alpha * logp_next)
    q1, q2 = ref.q(x, batch.actions)
    loss_q = 0.5 * np.mean((d(q1) - y) ** 2) + 0.5 * np.mean((d(q2) - y) ** 2)
    assert math.isclose(metrics["loss_q"], loss_q, rel_tol=1e-5)
    # actor: after the critic step, so replay that step on the reference
    loss = 0.5 * ((q1 - torch.tensor(y).float()) ** 2).mean() + 0.5 * ((q2 - torch.tensor(y).float()) ** 2).mean()
    ref.opt_q.zero_grad()
    loss.backward()
    ref.opt_q.step()
    mean, log_std = ref.policy(x)
    u = mean + torch.randn_like(mean) * log_std.exp()
    a = torch.tanh(u)
    logp = np_tanh_log_prob(d(a), d(mean), d(log_std), d(u))
    aq1, aq2 = ref.q(x, a)
    loss_pi = np.mean(alpha * logp - np.minimum(d(aq1), d(aq2)))
    assert math.isclose(metrics["loss_pi"], loss_pi, rel_tol=1e-5)
    # temperature: H̄ = −A/2
    loss_alpha = -math.log(0.01) * (logp.mean() - ACTION_DIM / 2)
    assert math.isclose(metrics["loss_alpha"], loss_alpha, rel_tol=1e-5)
    assert metrics["alpha"] < 0.01  # log π > H̄ here ⇒ α decreases
    for p, p_ref in zip(sac.q.parameters(), ref.q.parameters()):
        torch.testing.assert_close(p, p_ref)


def test_time_limit_is_terminal_no_bootstrap_from_huge_target():
    sac = make_sac(method="metra")
    with torch.no_grad():
        for net in (sac.q_target.q1, sac.q_target.q2):
            net.output.bias.fill_(1e4)
    batch = random_batch(seed=2, done_every=1)  # every transition is a path end
    rewards = torch.randn(32)
    ref_q1, ref_q2 = sac.q(torch.cat([batch.obs, batch.skills], 1), batch.actions)
    expected = 0.5 * ((ref_q1 - rewards) ** 2).mean() + 0.5 * ((ref_q2 - rewards) ** 2).mean()
    assert math.isclose(sac.update(batch, rewards)["loss_q"], expected.item(), rel_tol=1e-5)


def test_policy_step_computes_no_q_weight_gradients():
    sac = make_sac(method="metra")
    ref = copy.deepcopy(sac)
    batch = random_batch(seed=3)
    q_before = [p.detach().clone() for p in sac.q.parameters()]
    for p in sac.q.parameters():
        p.grad = None
    x = torch.cat([batch.obs, batch.skills], 1)
    torch.manual_seed(5)
    sac._actor_step(x, sac.log_alpha.detach().exp())
    assert all(p.grad is None for p in sac.q.parameters())
    assert all(p.requires_grad for p in sac.q.parameters())
    assert all(torch.equal(a, b) for a, b in zip(q_before, sac.q.parameters()))
    # ... while the policy gradient is the one of the full loss (Q weights trainable)
    torch.manual_seed(5)
    actions, log_pi = ref.policy.sample(x)
    q1, q2 = ref.q(x, actions)
    loss = (sac.log_alpha.detach().exp() * log_pi - torch.minimum(q1, q2)).mean()
    grads = torch.autograd.grad(loss, list(ref.policy.parameters()))
    for p, g in zip(sac.policy.parameters(), grads):
        torch.testing.assert_close(p.grad, g)


def test_full_update_leaves_the_critic_gradients_untouched_by_the_actor():
    sac = make_sac(method="metra")
    ref = copy.deepcopy(sac)
    batch, rewards = random_batch(seed=4), torch.randn(32)
    torch.manual_seed(3)
    sac.update(batch, rewards)
    torch.manual_seed(3)
    x = torch.cat([batch.obs, batch.skills], 1)
    xn = torch.cat([batch.next_obs, batch.skills], 1)
    ref._critic_step(batch, rewards, x, xn, ref.log_alpha.detach().exp())
    for p, p_ref in zip(sac.q.parameters(), ref.q.parameters()):
        torch.testing.assert_close(p.grad, p_ref.grad)


def test_polyak_after_every_update():
    sac = make_sac(method="metra", tau=0.1)
    old_target = [p.clone() for p in sac.q_target.parameters()]
    sac.update(random_batch(seed=5), torch.randn(32))
    for t_new, t_old, q in zip(sac.q_target.parameters(), old_target, sac.q.parameters()):
        torch.testing.assert_close(t_new, 0.9 * t_old + 0.1 * q)
    assert all(not p.requires_grad for p in sac.q_target.parameters())


def test_target_entropy_is_minus_half_action_dim_times_coef():
    assert make_sac(target_entropy_coef=1.0).target_entropy == -ACTION_DIM / 2
    assert make_sac(target_entropy_coef=3.0).target_entropy == -3.0 * ACTION_DIM / 2


def _steepen_q(sac):
    """Scale the Q output layers so that both ∂L_Q/∂θ and ∂Q/∂a (the actor's gradient) are large."""
    with torch.no_grad():
        for net in (sac.q.q1, sac.q.q2):
            net.output.weight.mul_(1e4)


def _grad_norm(params):
    return torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in params if p.grad is not None])).item()


@pytest.mark.parametrize("method,clipped", [("rsd", True), ("metra", False), ("dads", False)])
def test_grad_norm_clip_for_rsd_only(method, clipped):
    sac = make_sac(method=method)
    _steepen_q(sac)
    sac.update(random_batch(seed=6), torch.full((32,), 1e4))
    q_norm, pi_norm = _grad_norm(sac.q.parameters()), _grad_norm(sac.policy.parameters())
    if clipped:
        assert q_norm <= 3.0 * (1 + 1e-5) and pi_norm <= 3.0 * (1 + 1e-5)
    else:
        assert q_norm > 3.0 and pi_norm > 3.0


def test_explicit_clip_applies_to_a_baseline():
    sac = make_sac(method="metra", grad_clip_norm=1.0)
    _steepen_q(sac)
    sac.update(random_batch(seed=6), torch.full((32,), 1e4))
    assert _grad_norm(sac.q.parameters()) <= 1.0 + 1e-5
    assert _grad_norm(sac.policy.parameters()) <= 1.0 + 1e-5


def test_value_is_the_mean_over_n_samples_of_soft_q():
    sac = make_sac()
    for _ in range(2):
        sac.update(random_batch(seed=8), torch.randn(32))
    s0 = torch.randn(OBS_DIM)
    z = torch.randn(6, SKILL_DIM)
    torch.manual_seed(11)
    got = sac.value(s0, z, n_samples=3)
    torch.manual_seed(11)
    x = torch.cat([s0.expand(6, -1), z], 1)
    with torch.no_grad():
        mean, log_std = sac.policy(x)
        noise = torch.randn(3, 6, ACTION_DIM)
        a = torch.tanh(mean + noise * log_std.exp())
        logp = np_tanh_log_prob(d(a), d(mean)[None], d(log_std)[None])  # log-prob recovered from the action
        q1, q2 = sac.q(x.repeat(3, 1), a.reshape(18, -1))
    v = np.minimum(d(q1), d(q2)).reshape(3, 6) - sac.log_alpha.exp().item() * logp
    np.testing.assert_allclose(got.numpy(), v.mean(0), rtol=1e-4, atol=1e-6)
    assert got.shape == (6,) and not got.requires_grad


def test_value_accepts_s0_as_row_or_batch_and_n_matters():
    sac = make_sac()
    s0 = torch.randn(OBS_DIM)
    z = torch.randn(4, SKILL_DIM)
    outs = []
    for s in (s0, s0[None], s0.expand(4, -1)):
        torch.manual_seed(2)
        outs.append(sac.value(s, z, 3))
    torch.testing.assert_close(outs[0], outs[1])
    torch.testing.assert_close(outs[0], outs[2])
    torch.manual_seed(2)
    assert not torch.allclose(outs[0], sac.value(s0, z, 1))


def test_non_finite_rewards_raise_naming_the_q_loss():
    sac = make_sac()
    rewards = torch.randn(32)
    rewards[3] = float("nan")
    with pytest.raises(FloatingPointError, match="non-finite q loss"):
        sac.update(random_batch(seed=9), rewards)


def test_finalize_metrics_names_the_first_bad_loss_and_converts_once():
    good = finalize_metrics({"a": torch.tensor(1.5)}, {"x": torch.tensor(2)})
    assert good == {"loss_a": 1.5, "x": 2.0} and all(type(v) is float for v in good.values())
    with pytest.raises(FloatingPointError, match="non-finite pi loss"):
        finalize_metrics({"q": torch.tensor(0.0), "pi": torch.tensor(float("inf")), "alpha": torch.tensor(float("nan"))}, {})
    # non-finite extras are reported, not raised
    assert math.isnan(finalize_metrics({"q": torch.tensor(0.0)}, {"x": torch.tensor(float("nan"))})["x"])


def test_lr_alpha_zero_keeps_alpha_at_its_initial_value_while_the_rest_learns():
    # METRA's kitchen recipe (--sac_lr_a -1): α fixed at alpha_init.
    sac = SAC(make_cfg(lr_alpha=0.0, alpha_init=0.01), OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu")
    before = sac.log_alpha.detach().clone()
    q_before = [p.detach().clone() for p in sac.q.parameters()]
    for seed in range(3):
        batch = random_batch(seed=seed)
        sac.update(batch, torch.randn(batch.obs.shape[0]))
    assert torch.equal(sac.log_alpha.detach(), before) and math.isclose(before.exp().item(), 0.01, rel_tol=1e-6)
    assert any(not torch.equal(a, b.detach()) for a, b in zip(q_before, sac.q.parameters(), strict=True))
