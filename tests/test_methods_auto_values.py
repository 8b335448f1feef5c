"""The config's "auto" values resolved by rsd.methods.base (grad clip, λ₀, skill dim)."""

import math

import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg

from rsd.methods import effective_grad_clip, effective_lambda_init, effective_skill_dim, make_method


@pytest.mark.parametrize("method,expected", [("rsd", 3.0), ("metra", 0.0), ("lsd", 0.0), ("diayn", 0.0), ("dads", 0.0)])
def test_auto_grad_clip(method, expected):
    assert effective_grad_clip(make_cfg(method=method)) == expected
    assert effective_grad_clip(make_cfg(method=method, grad_clip_norm=0.0)) == 0.0
    assert effective_grad_clip(make_cfg(method=method, grad_clip_norm=5.0)) == 5.0


def test_auto_lambda_init():
    assert effective_lambda_init(make_cfg(method="rsd")) == 20.0
    assert effective_lambda_init(make_cfg(method="metra")) == 30.0
    assert effective_lambda_init(make_cfg(method="metra", dual_lambda_init=20.0)) == 20.0
    assert effective_lambda_init(make_cfg(method="rsd"), method="metra") == 30.0
    with pytest.raises(ValueError, match="dual_lambda_init"):
        effective_lambda_init(make_cfg(dual_lambda_init=-1.0))


def test_auto_skill_dim():
    assert effective_skill_dim(make_cfg(env="pointmaze-large")) == 2
    assert effective_skill_dim(make_cfg(env="antmaze-large")) == 4
    assert effective_skill_dim(make_cfg(env="antmaze-medium")) == 4
    assert effective_skill_dim(make_cfg(env="pointmaze-large", skill_dim=5)) == 5
    with pytest.raises(ValueError, match="cheetah"):
        effective_skill_dim(make_cfg(env="cheetah"))


def test_method_uses_its_own_name_for_auto_values():
    # cfg.method says metra, but the RSD method still starts at λ = 20 and clips at 3.
    torch.manual_seed(0)
    method = make_method("rsd", make_cfg(method="metra"), OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    assert math.isclose(method.dual.value().item(), 20.0, rel_tol=1e-6)
    assert method.grad_clip == 3.0
