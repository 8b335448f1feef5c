"""``compile_mode``: the networks compiled with ``torch.compile`` for the gradient steps, the same arithmetic up to
rounding, checkpoints unchanged; bad values and seed groups are refused before anything runs."""

from __future__ import annotations

import dataclasses

import pytest
import torch

import rsd.config as C
from rsd.agent import build_agent
from rsd.nets import MLP
from rsd.training.vectorised import check_group


def _outputs(method, sac, obs: torch.Tensor, skills: torch.Tensor, actions: torch.Tensor) -> list[torch.Tensor]:
    x = torch.cat([obs, skills], dim=-1)
    mean, log_std = sac.policy(x)
    q1, q2 = sac.q(x, actions)
    return [method.encoder.mean(obs), mean, log_std, q1, q2]


def test_compiled_networks_compute_the_eager_values_and_gradients():
    """φ, π and both Qs, compiled, against the same networks eager, from the same weights and inputs: every
    output and every parameter's gradient agree within 1e-4 of that tensor's largest value. Compiling fuses
    the bias additions and activations into neighbouring kernels and may sum a gradient over the 64 rows in
    another order; it changes no formula. Two orders of a float32 sum of 64 terms differ by at most about
    64·2⁻²⁴ ≈ 4e-6 of the terms' size, so 1e-4 leaves a factor of 25 for terms larger than the tensor's
    largest value, on any CPU. (A whole optimiser step is not compared element by element: Adam's
    first step moves a parameter whose gradient is near 0 by anything up to lr, so an ulp there is not one
    after the step.)"""
    cfg = C.resolve(C.make_config("cpu", "metra", "pointmaze-large", hidden_dim=32, batch_size=64))
    torch.manual_seed(0)
    method, sac, _ = build_agent(cfg, 4, 2, "cpu")
    torch.manual_seed(0)
    method_c, sac_c, _ = build_agent(dataclasses.replace(cfg, compile_mode="default"), 4, 2, "cpu")
    g = torch.Generator().manual_seed(1)
    obs, actions = torch.randn(64, 4, generator=g), torch.rand(64, 2, generator=g) * 2 - 1
    skills = torch.nn.functional.normalize(torch.randn(64, 2, generator=g), dim=-1)
    eager = _outputs(method, sac, obs, skills, actions)
    compiled = _outputs(method_c, sac_c, obs, skills, actions)
    weights = [torch.randn(t.shape, generator=g) for t in eager]
    for out in (eager, compiled):
        sum((w * t).sum() for w, t in zip(weights, out, strict=True)).backward()
    for e, c in zip(eager, compiled, strict=True):
        assert (c - e).abs().max().item() <= 1e-4 * e.abs().max().item()
    nets = [(method.encoder, method_c.encoder), (sac.policy, sac_c.policy), (sac.q, sac_c.q)]
    for plain, twin in nets:
        for (name, p), q in zip(plain.named_parameters(), twin.parameters(), strict=True):
            assert (p.grad is None) == (q.grad is None), name
            if p.grad is None:  # a part of the network these outputs do not use (the encoder's std head)
                continue
            assert (q.grad - p.grad).abs().max().item() <= 1e-4 * p.grad.abs().max().item() + 1e-12, name


def test_compiling_keeps_the_parameters_and_the_state_dict():
    cfg = C.resolve(C.make_config("cpu", "rsd", "pointmaze-large", hidden_dim=32, batch_size=64))
    torch.manual_seed(0)
    method, sac, _ = build_agent(cfg, 4, 2, "cpu")
    keys = list(sac.state_dict()["policy"]) + list(method.state_dict()["modules"]["encoder"])
    params = [id(p) for p in sac.policy.parameters()]
    torch.manual_seed(0)
    method_c, sac_c, _ = build_agent(dataclasses.replace(cfg, compile_mode="default"), 4, 2, "cpu")
    assert list(sac_c.state_dict()["policy"]) + list(method_c.state_dict()["modules"]["encoder"]) == keys
    assert sum(isinstance(m, MLP) and m._compiled_call_impl is not None for m in sac_c.policy.modules()) == 1
    assert not any(isinstance(m, MLP) and m._compiled_call_impl is not None for m in sac.policy.modules())
    assert [id(p) for p in sac.policy.parameters()] == params


def test_compile_mode_is_checked_and_kept_out_of_the_hash():
    with pytest.raises(C.ConfigError, match="compile_mode must be one of"):
        C.validate(C.make_config("cpu", "metra", "pointmaze-large", compile_mode="fast"))
    plain = C.make_config("cpu", "metra", "pointmaze-large")
    assert C.config_hash(plain) == C.config_hash(dataclasses.replace(plain, compile_mode="default"))
    assert "compile_mode" not in C.to_dict(plain) or C.from_dict({k: v for k, v in C.to_dict(plain).items()
                                                                    if k != "compile_mode"}).compile_mode == ""


def test_seeds_trained_together_refuse_compile_mode():
    cfgs = [C.make_config("cpu", "metra", "pointmaze-large", seed=s, compile_mode="default") for s in (0, 1)]
    with pytest.raises(C.ConfigError, match="compile_mode applies to single runs"):
        check_group(cfgs)
