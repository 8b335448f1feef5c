"""RSD's ψ, φ objective terms and policy reward on hand-made tensors (docs/reference.md §4, §5, §6.1)."""

import dataclasses
import math

import numpy as np
import torch
from _train_cfg import OBS_DIM, make_cfg, random_batch
from hypothesis import given, settings
from hypothesis import strategies as st

from rsd.methods.rsd import RSD, psi, rsd_phi_objective, rsd_phi_terms, rsd_reward

T = 300


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def test_psi_is_tanh_of_two_phi_over_t():
    phi = t([[0.0, 150.0, -300.0], [75.0, -15.0, 3000.0]])
    expected = np.tanh(2.0 * phi.numpy().astype(np.float64) / T)
    np.testing.assert_allclose(psi(phi, T).numpy(), expected, rtol=1e-6)
    assert psi(t([[150.0]]), T).item() == np.float32(math.tanh(1.0))


def test_constraint_is_clamped_at_slack_over_t():
    psi_s = t([[0.0, 0.0], [0.1, 0.2], [0.0, 0.0]])
    psi_next = t([[0.0, 0.0], [0.4, 0.6], [0.001, 0.0]])  # step lengths 0, 0.5, 0.001
    psi_0 = torch.zeros(3, 2)
    terms = rsd_phi_terms(psi_s, psi_next, psi_0, torch.ones(3, 2), T, dual_slack=1e-3)
    expected = [1e-3 / T, 1.0 / T - 0.5, 1e-3 / T]  # 1/T − 0.001 = 0.00233 > ε/T, so clamped too
    np.testing.assert_allclose(terms["constraint"].numpy(), expected, rtol=1e-5)


def test_constraint_just_below_the_clamp_is_not_clamped():
    step = 1.0 / T - 1e-6  # c1 = 1e-6 < ε/T = 3.33e-6
    terms = rsd_phi_terms(t([[0.0]]), t([[step]]), t([[0.0]]), t([[1.0]]), T, dual_slack=1e-3)
    assert terms["constraint"].item() == np.float32(1.0 / T) - np.float32(step)


def test_centring_is_minus_norm_of_psi_0():
    psi_0 = t([[0.3, 0.4], [0.0, 0.0], [-0.6, 0.8]])
    terms = rsd_phi_terms(torch.zeros(3, 2), torch.zeros(3, 2), psi_0, torch.ones(3, 2), T, 1e-3)
    np.testing.assert_allclose(terms["centring"].numpy(), [-0.5, 0.0, -1.0], rtol=1e-6)


def test_objective_weights_terms_and_centring_weight():
    terms = {"direction": t([0.2, 0.4]), "constraint": t([-0.1, 0.0]), "centring": t([-0.5, -0.3])}
    lam = t(20.0)
    got = rsd_phi_objective(terms, lam, centring_weight=2.0).item()
    expected = np.mean([0.2 + 20 * -0.1 + 2 * -0.5, 0.4 + 0.0 + 2 * -0.3])
    assert math.isclose(got, expected, rel_tol=1e-6)


def test_direction_term_value():
    # z − ψ_s = (3, 4) → u = (0.6, 0.8); step (0.1, 0.2) → 0.06 + 0.16 = 0.22
    terms = rsd_phi_terms(t([[0.0, 0.0]]), t([[0.1, 0.2]]), t([[0.0, 0.0]]), t([[3.0, 4.0]]), T, 1e-3)
    assert math.isclose(terms["direction"].item(), 0.22, rel_tol=1e-5)


def test_direction_toward_the_skill_ignores_where_psi_is():
    # repr_direction=skill: u = z/‖z‖ = (0.6, 0.8) wherever ψ_s is; step (0.1, 0.2) → 0.22 from ψ_s = (2, −1) too
    for psi_s in ([[0.0, 0.0]], [[2.0, -1.0]]):
        start = t(psi_s)
        terms = rsd_phi_terms(start, start + t([[0.1, 0.2]]), t([[0.0, 0.0]]), t([[3.0, 4.0]]), T, 1e-3, 1.0, "skill")
        assert math.isclose(terms["direction"].item(), 0.22, rel_tol=1e-5)
    goal = rsd_phi_terms(t([[2.0, -1.0]]), t([[2.1, -0.8]]), t([[0.0, 0.0]]), t([[3.0, 4.0]]), T, 1e-3, 1.0, "goal")
    assert not math.isclose(goal["direction"].item(), 0.22, rel_tol=1e-3)  # (1, 5)/√26 · (0.1, 0.2) = 0.216


def test_direction_gradient_does_not_flow_through_u():
    rng = np.random.default_rng(0)
    psi_s_np = rng.uniform(-0.5, 0.5, (6, 3))
    psi_n_np = psi_s_np + rng.normal(0, 0.01, (6, 3))
    z_np = rng.uniform(-1, 1, (6, 3))
    psi_s = torch.tensor(psi_s_np, requires_grad=True)
    psi_n = torch.tensor(psi_n_np, requires_grad=True)
    terms = rsd_phi_terms(psi_s, psi_n, torch.zeros(6, 3, dtype=torch.float64), torch.tensor(z_np), T, 1e-3)
    terms["direction"].sum().backward()
    to_goal = z_np - psi_s_np
    u = to_goal / (np.linalg.norm(to_goal, axis=1, keepdims=True) + 1e-8)
    # With u a constant, ∂/∂ψ_s' = u and ∂/∂ψ_s = −u exactly.
    np.testing.assert_allclose(psi_n.grad.numpy(), u, rtol=1e-12)
    np.testing.assert_allclose(psi_s.grad.numpy(), -u, rtol=1e-12)


def _manual_rsd_loss(method, batch, lam, cfg, detach_u=True):
    """The docs/reference.md §5 φ loss written out independently, with u computed from a separate no-grad forward."""
    enc = method.encoder
    ps = torch.tanh(2 * enc.mean(batch.obs) / cfg.max_path_length)
    if detach_u:
        psi_s_const = ps.detach().numpy()
        to_goal = batch.skills.numpy() - psi_s_const
        u = torch.tensor(to_goal / (np.linalg.norm(to_goal, axis=1, keepdims=True) + 1e-8))
    else:
        to_goal = batch.skills - ps
        u = to_goal / (to_goal.norm(dim=1, keepdim=True) + 1e-8)
    pn = torch.tanh(2 * enc.mean(batch.next_obs) / cfg.max_path_length)
    p0 = torch.tanh(2 * enc.mean(batch.s0) / cfg.max_path_length)
    c = torch.clamp(1 / cfg.max_path_length - (ps - pn).norm(dim=1), max=cfg.dual_slack / cfg.max_path_length)
    obj = ((pn - ps) * u).sum(1) + lam * c - cfg.centring_weight * p0.norm(dim=1)
    return -obj.mean()


def test_phi_update_gradient_matches_manual_computation():
    torch.manual_seed(0)
    cfg = make_cfg(method="rsd", grad_clip_norm=0.0, centring_weight=0.7, max_path_length=30)
    method = RSD(cfg, OBS_DIM, 2, 3, "cpu")
    # Large next-state jumps so that the constraint and the direction term both carry gradient.
    batch = random_batch(n=16, seed=3)
    batch = dataclasses.replace(batch, next_obs=batch.obs + 3.0 * torch.randn(16, OBS_DIM))
    reference = [p.detach().clone() for p in method.encoder.parameters()]
    manual = _manual_rsd_loss(method, batch, 20.0, cfg)
    manual_grads = torch.autograd.grad(manual, list(method.encoder.mean_net.parameters()))
    through_u = _manual_rsd_loss(method, batch, 20.0, cfg, detach_u=False)
    through_u_grads = torch.autograd.grad(through_u, list(method.encoder.mean_net.parameters()))

    metrics = method.update_representation(batch)

    assert math.isclose(metrics["loss_phi"], manual.item(), rel_tol=1e-5)
    for p, g in zip(method.encoder.mean_net.parameters(), manual_grads):
        np.testing.assert_allclose(p.grad.numpy(), g.numpy(), rtol=2e-3, atol=1e-7)
    # The same loss with gradient through u gives visibly different gradients, so the check above bites.
    first = method.encoder.mean_net.hidden[0].weight.grad
    assert (first - through_u_grads[0]).abs().max() > 100 * (first - manual_grads[0]).abs().max()
    assert all(p.grad is None for p in method.encoder.std_net.parameters())
    changed = [not torch.equal(a, b) for a, b in zip(reference, method.encoder.parameters())]
    assert any(changed)


def test_reward_is_t_times_clipped_distance_decrease():
    z = t([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    psi_s = t([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    psi_n = t([[0.003, 0.0], [-0.5, 0.0], [0.0, 0.5]])
    # distance decreases: 0.003, −0.5, 0.5
    got = rsd_reward(psi_s, psi_n, z, max_path_length=T, max_step=300).numpy()
    np.testing.assert_allclose(got, [0.9, -150.0, 150.0], rtol=1e-4)
    clipped = rsd_reward(psi_s, psi_n, z, max_path_length=T, max_step=1).numpy()
    np.testing.assert_allclose(clipped, [0.9, -1.0, 1.0], rtol=1e-4)


def test_reward_uses_updated_phi_and_matches_formula():
    torch.manual_seed(1)
    cfg = make_cfg(method="rsd")
    method = RSD(cfg, OBS_DIM, 2, 3, "cpu")
    batch = random_batch(seed=4)
    method.update_representation(batch)
    with torch.no_grad():
        ps = psi(method.encoder.mean(batch.obs), T).numpy().astype(np.float64)
        pn = psi(method.encoder.mean(batch.next_obs), T).numpy().astype(np.float64)
    z = batch.skills.numpy().astype(np.float64)
    dd = np.linalg.norm(z - ps, axis=1) - np.linalg.norm(z - pn, axis=1)
    expected = T * np.clip(dd, -1.0, 1.0)
    # fp32 difference of two O(1) norms, times T: ~1e-7·300 absolute error.
    np.testing.assert_allclose(method.rewards(batch).numpy(), expected, rtol=1e-3, atol=2e-4)


def test_dual_step_moves_lambda_against_the_constraint_sign():
    torch.manual_seed(2)
    cfg = make_cfg(method="rsd", lr_dual=0.1)
    method = RSD(cfg, OBS_DIM, 2, 3, "cpu")
    still = random_batch(seed=5)
    still = dataclasses.replace(still, next_obs=still.obs.clone())  # c = ε/T > 0
    method.update_representation(still)
    assert method.dual.value().item() < 20.0
    jumpy = dataclasses.replace(still, next_obs=still.obs + 1e3)  # c ≈ −‖Δψ‖ < 0
    before = method.dual.value().item()
    method.update_representation(jumpy)
    assert method.dual.value().item() > before


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=4, max_size=4),
    st.integers(1, 300),
)
def test_reward_bounded_by_k_and_psi_bounded(values, k):
    phi = t([values[:2], values[2:]])
    p = psi(phi, T)
    assert torch.all(p.abs() <= 1.0)
    r = rsd_reward(p[:1], p[1:], t([[0.5, -0.5]]), T, k)
    assert abs(r.item()) <= k * (1 + 1e-5)
