"""Network construction, initialisation, clamps and the TanhNormal log-prob (docs/reference.md §2)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from rsd.dists import diagonal_normal_log_prob, tanh_normal_log_prob
from rsd.nets import (
    Encoder,
    SpectralLinear,
    TanhGaussianPolicy,
    TwinQ,
    autocast,
    policy_tanh,
)


def numpy_tanh_normal_log_prob(action, mean, log_std, pre_tanh=None):
    if pre_tanh is None:
        pre_tanh = 0.5 * np.log((1 + 1e-6 + action) / (1 + 1e-6 - action))
    std = np.exp(log_std)
    normal = -0.5 * ((pre_tanh - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    return (normal - np.log(1 - action**2 + 1e-6)).sum(-1)


def test_policy_init_follows_the_authors():
    torch.manual_seed(0)
    hidden, a = 512, 3
    policy = TanhGaussianPolicy(20, a, hidden, 2)
    for layer in policy.net.hidden:
        bound = math.sqrt(6.0 / (layer.in_features + layer.out_features))  # xavier-uniform
        assert layer.weight.abs().max() <= bound
        assert layer.weight.abs().max() > 0.9 * bound
        assert torch.count_nonzero(layer.bias) == 0
    head = policy.net.output.weight
    expected_std = 0.1 * math.sqrt(2.0 / (hidden + a))  # each head: fan_in H, fan_out A, × 0.1
    for half in head.split(a):
        assert abs(half.std().item() / expected_std - 1) < 0.1
    assert torch.count_nonzero(policy.net.output.bias) == 0
    assert policy.net.activation is policy_tanh  # the bits of torch.tanh (tests/test_nets_policy_tanh.py)


def relu_layers_with_zero_bias(*nets):
    """Every layer of ``nets`` (ReLU MLPs) with its fan-in + fan-out; asserts the activation and zero biases."""
    for net in nets:
        assert net.activation is torch.relu
        for layer in [*net.hidden, net.output]:
            assert torch.count_nonzero(layer.bias) == 0
            yield layer, layer.in_features + layer.out_features


def test_q_init_is_xavier_normal_relu():
    torch.manual_seed(0)
    q = TwinQ(30, 2, 400, 2)
    for layer, fans in relu_layers_with_zero_bias(q.q1, q.q2):
        assert abs(layer.weight.std().item() / math.sqrt(2.0 / fans) - 1) < 0.15
    assert not torch.equal(q.q1.hidden[0].weight, q.q2.hidden[0].weight)


def test_encoder_init_is_xavier_uniform_and_std_starts_near_one():
    torch.manual_seed(0)
    enc = Encoder(6, 2, 64, 2)
    for layer, fans in relu_layers_with_zero_bias(enc.mean_net, enc.std_net):
        assert layer.weight.abs().max() <= math.sqrt(6.0 / fans)
    _, log_std = enc(torch.zeros(4, 6))
    assert torch.all(log_std == 0)  # zero input ⇒ output = bias = log(init_std 1)


def test_log_std_is_clamped_to_log_1e6_and_2():
    policy = TanhGaussianPolicy(4, 2, 8, 2)
    with torch.no_grad():
        policy.net.output.bias[2:] = torch.tensor([50.0, -50.0])
    _, log_std = policy(torch.zeros(3, 4))
    np.testing.assert_allclose(log_std[:, 0].detach().numpy(), 2.0)
    np.testing.assert_allclose(log_std[:, 1].detach().numpy(), math.log(1e-6), rtol=1e-6)


def test_encoder_log_std_floor():
    enc = Encoder(3, 2, 8, 1)
    with torch.no_grad():
        enc.std_net.output.bias[:] = -100.0
    _, log_std = enc(torch.zeros(2, 3))
    np.testing.assert_allclose(log_std.detach().numpy(), math.log(1e-6), rtol=1e-6)


def test_tanh_normal_log_prob_matches_numpy_with_and_without_pre_tanh():
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 1, (7, 3))
    log_std = rng.uniform(-2, 1, (7, 3))
    u = mean + np.exp(log_std) * rng.normal(0, 1, (7, 3))
    a = np.tanh(u)
    tt = lambda x: torch.tensor(x)  # noqa: E731
    got = tanh_normal_log_prob(tt(a), tt(mean), tt(log_std), pre_tanh=tt(u)).numpy()
    np.testing.assert_allclose(got, numpy_tanh_normal_log_prob(a, mean, log_std, u), rtol=1e-10)
    got_inv = tanh_normal_log_prob(tt(a), tt(mean), tt(log_std)).numpy()
    np.testing.assert_allclose(got_inv, numpy_tanh_normal_log_prob(a, mean, log_std), rtol=1e-10)


def test_sample_log_prob_uses_the_pre_tanh_value():
    torch.manual_seed(3)
    policy = TanhGaussianPolicy(4, 2, 16, 2).double()
    x = torch.randn(5, 4, dtype=torch.float64)
    torch.manual_seed(9)
    action, log_prob = policy.sample(x)
    mean, log_std = policy(x)
    torch.manual_seed(9)
    noise = torch.randn_like(mean)
    u = mean + noise * log_std.exp()
    expected = numpy_tanh_normal_log_prob(
        action.detach().numpy(), mean.detach().numpy(), log_std.detach().numpy(), u.detach().numpy()
    )
    np.testing.assert_allclose(action.detach().numpy(), np.tanh(u.detach().numpy()), rtol=1e-12)
    np.testing.assert_allclose(log_prob.detach().numpy(), expected, rtol=1e-10)
    assert torch.equal(policy.mode(x), torch.tanh(mean))


def test_sample_is_reparameterised():
    policy = TanhGaussianPolicy(4, 2, 16, 2)
    action, log_prob = policy.sample(torch.randn(5, 4))
    (action.sum() + log_prob.sum()).backward()
    assert policy.net.output.weight.grad is not None
    assert policy.net.output.weight.grad.abs().sum() > 0


def test_diagonal_normal_log_prob_matches_numpy():
    rng = np.random.default_rng(1)
    x, mean, log_std = rng.normal(size=(3, 5, 2))
    expected = (-0.5 * ((x - mean) / np.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
    got = diagonal_normal_log_prob(torch.tensor(x), torch.tensor(mean), torch.tensor(log_std)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_spectral_norm_converges_to_unit_spectral_norm_in_train_mode_only():
    torch.manual_seed(0)
    layer = SpectralLinear(12, 7)
    x = torch.randn(3, 12)
    for _ in range(50):
        layer(x)
    w = layer.normalised_weight().detach()
    assert abs(torch.linalg.matrix_norm(w, ord=2).item() - 1.0) < 1e-4
    layer.eval()
    u = layer._u.clone()
    layer(x)
    assert torch.equal(u, layer._u)


def test_spectral_power_iterations_count():
    torch.manual_seed(0)
    a, b = SpectralLinear(6, 5), SpectralLinear(6, 5, power_iterations=2)
    b.load_state_dict(a.state_dict())
    x = torch.randn(2, 6)
    a(x)
    a(x)
    b(x)
    assert torch.allclose(a._u, b._u, atol=1e-7) and torch.allclose(a._v, b._v, atol=1e-7)


def test_encoder_spectral_norm_covers_every_linear_layer():
    enc = Encoder(4, 2, 8, 2, spectral_norm=True)
    linears = [m for m in enc.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 6 and all(isinstance(m, SpectralLinear) for m in linears)


@pytest.mark.parametrize("net", ["policy", "q", "encoder"])
def test_bf16_autocast_keeps_outputs_fp32(net):
    torch.manual_seed(0)
    x = torch.randn(4, 6)
    with autocast("bf16", "cpu"):
        if net == "policy":
            outs = TanhGaussianPolicy(6, 2, 16, 2)(x)
        elif net == "q":
            outs = TwinQ(4, 2, 16, 2)(x[:, :4], x[:, 4:])
        else:
            outs = (Encoder(6, 2, 16, 2).mean(x),)
    assert all(o.dtype == torch.float32 for o in outs)


def test_autocast_disabled_for_fp32():
    with autocast("fp32", "cpu"):
        assert not torch.is_autocast_enabled("cpu")
    with autocast("bf16", "cpu"):
        assert torch.is_autocast_enabled("cpu")


@settings(max_examples=50, deadline=None)
@given(st.floats(-8, 8), st.floats(-5, 1.5))
def test_tanh_log_prob_finite_over_a_wide_range(mean, log_std):
    m, s = torch.tensor([[mean]]), torch.tensor([[log_std]])
    u = m + s.exp() * 3.0
    lp = tanh_normal_log_prob(torch.tanh(u), m, s, pre_tanh=u)
    assert torch.isfinite(lp).all()
