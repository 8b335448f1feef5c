"""METRA's reward and constraint (mean over dims), its dual step, and LSD's unconstrained spectral φ (docs/reference.md §9)."""

import copy
import dataclasses
import math

import numpy as np
import torch
from _train_cfg import OBS_DIM, make_cfg, random_batch
from hypothesis import given, settings
from hypothesis import strategies as st

from rsd.methods.lsd import LSD
from rsd.methods.metra import METRA, inner_product_reward, metra_constraint
from rsd.nets import SpectralLinear


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def test_inner_product_reward():
    phi_s = t([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    phi_n = t([[1.0, 2.0, 2.0], [1.0, 0.0, 3.0]])
    z = t([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    np.testing.assert_allclose(inner_product_reward(phi_s, phi_n, z).numpy(), [1.0, -0.6 + 1.6], rtol=1e-6)


def test_constraint_uses_the_mean_over_dims():
    phi_s = torch.zeros(3, 3)
    phi_n = t([[1.0, 2.0, 2.0], [0.1, 0.0, 0.0], [1.0, 1.0, 1.0]])
    # mean squared step: 3, 0.01/3, 1 → 1 − that, clamped at ε = 1e-3
    got = metra_constraint(phi_s, phi_n, dual_slack=1e-3).numpy()
    np.testing.assert_allclose(got, [-2.0, 1e-3, 0.0], rtol=1e-6, atol=1e-7)
    # ‖Δφ‖² = d (here 3) is exactly on the boundary: the mean, not the sum, is compared with 1.
    assert metra_constraint(phi_s[:1], t([[1.0, 1.0, 1.0]]), 1e-3).item() == 0.0


def test_metra_phi_loss_matches_manual():
    torch.manual_seed(0)
    cfg = make_cfg(method="metra")
    method = METRA(cfg, OBS_DIM, 2, 3, "cpu")
    batch = random_batch(seed=1)
    with torch.no_grad():
        ps = method.encoder.mean(batch.obs).double().numpy()
        pn = method.encoder.mean(batch.next_obs).double().numpy()
    z = batch.skills.double().numpy()
    r = ((pn - ps) * z).sum(1)
    c = np.minimum(1 - ((pn - ps) ** 2).mean(1), 1e-3)
    metrics = method.update_representation(batch)
    assert math.isclose(metrics["loss_phi"], -(r + 30.0 * c).mean(), rel_tol=1e-5)
    assert math.isclose(metrics["loss_lambda"], math.log(30.0) * c.mean(), rel_tol=1e-5)
    assert math.isclose(metrics["constraint"], c.mean(), rel_tol=1e-5)


def test_metra_lambda_starts_at_30_and_follows_the_constraint():
    torch.manual_seed(0)
    method = METRA(make_cfg(method="metra", lr_dual=0.1), OBS_DIM, 2, 3, "cpu")
    assert math.isclose(method.dual.value().item(), 30.0, rel_tol=1e-6)
    batch = random_batch(seed=2)
    method.update_representation(dataclasses.replace(batch, next_obs=batch.obs.clone()))  # c = ε > 0
    assert method.dual.value().item() < 30.0


def test_metra_rewards_use_the_updated_phi():
    torch.manual_seed(0)
    method = METRA(make_cfg(method="metra", lr_phi=0.1), OBS_DIM, 2, 3, "cpu")
    batch = random_batch(seed=3)
    before = method.rewards(batch)
    method.update_representation(batch)
    after = method.rewards(batch)
    with torch.no_grad():
        expected = ((method.encoder.mean(batch.next_obs) - method.encoder.mean(batch.obs)) * batch.skills).sum(1)
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, expected, rtol=1e-5, atol=1e-6)


def test_lsd_has_no_constraint_and_spectral_phi():
    torch.manual_seed(0)
    method = LSD(make_cfg(method="lsd"), OBS_DIM, 2, 3, "cpu")
    assert "dual" not in method.modules and "dual" not in method.optimizers
    layers = [m for m in method.encoder.modules() if isinstance(m, torch.nn.Linear)]
    assert layers and all(isinstance(m, SpectralLinear) for m in layers)
    batch = random_batch(seed=4)
    twin = copy.deepcopy(method.encoder)  # same u, v: the same power iterations happen on the copy
    with torch.no_grad():
        phi = twin.mean(torch.cat([batch.obs, batch.next_obs]))
        expected = -inner_product_reward(phi[:32], phi[32:], batch.skills).mean()
    metrics = method.update_representation(batch)
    assert set(metrics) == {"loss_phi", "phi_reward"}
    assert math.isclose(metrics["loss_phi"], expected.item(), rel_tol=1e-5)
    assert torch.allclose(twin.mean_net.hidden[0]._u, method.encoder.mean_net.hidden[0]._u)


def test_lsd_phi_is_one_lipschitz_after_training_steps():
    torch.manual_seed(0)
    method = LSD(make_cfg(method="lsd", lr_phi=1e-2, hidden_dim=32), OBS_DIM, 2, 3, "cpu")
    for i in range(30):
        method.update_representation(random_batch(seed=i))
    for layer in method.encoder.mean_net.modules():
        if isinstance(layer, SpectralLinear):
            sigma = torch.linalg.matrix_norm(layer.normalised_weight().detach(), ord=2).item()
            assert abs(sigma - 1.0) < 0.05


def test_lsd_spectral_norm_flag_off():
    method = LSD(make_cfg(method="lsd", lsd_spectral_norm=False), OBS_DIM, 2, 3, "cpu")
    assert not any(isinstance(m, SpectralLinear) for m in method.encoder.modules())


def test_represent_does_not_advance_the_power_iteration():
    method = LSD(make_cfg(method="lsd"), OBS_DIM, 2, 3, "cpu")
    u = method.encoder.mean_net.hidden[0]._u.clone()
    method.represent(torch.randn(4, OBS_DIM))
    assert torch.equal(u, method.encoder.mean_net.hidden[0]._u)
    assert method.encoder.training


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-100, 100), min_size=6, max_size=6), st.floats(1e-5, 1e-1))
def test_constraint_never_exceeds_the_slack(values, slack):
    c = metra_constraint(t([values[:3]]), t([values[3:]]), slack)
    assert c.item() <= np.float32(slack)
