"""The config's "auto" values (grad clip, λ₀, skill dim) have one owner, rsd.config; networks refuse an
unresolved config instead of resolving it again."""

import math

import pytest
import torch
from _train_cfg import ACTION_DIM, DEFAULTS, OBS_DIM, SKILL_DIM

from rsd.config import ConfigError, auto_value, make_config, resolve, resolved
from rsd.methods import make_method
from rsd.sac import SAC


@pytest.mark.parametrize("method,expected", [("rsd", 3.0), ("metra", 0.0), ("lsd", 0.0), ("diayn", 0.0), ("dads", 0.0)])
def test_auto_grad_clip(method, expected):
    assert resolve(make_config("cpu", method, "pointmaze-large", grad_clip_norm=None)).grad_clip_norm == expected
    assert resolve(make_config("cpu", method, "pointmaze-large", grad_clip_norm=5.0)).grad_clip_norm == 5.0


def test_auto_lambda_init():
    assert auto_value("dual_lambda_init", "rsd", "pointmaze-large") == 20.0
    assert auto_value("dual_lambda_init", "metra", "pointmaze-large") == 30.0
    assert resolve(make_config("cpu", "metra", "pointmaze-large", dual_lambda_init=20.0)).dual_lambda_init == 20.0


def test_auto_skill_dim():
    assert auto_value("skill_dim", "rsd", "pointmaze-large") == 2
    assert auto_value("skill_dim", "rsd", "antmaze-large") == 4
    assert auto_value("skill_dim", "rsd", "antmaze-medium") == 4
    assert resolve(make_config("cpu", "rsd", "pointmaze-large", skill_dim=5)).skill_dim == 5
    with pytest.raises(ConfigError, match="cheetah"):
        auto_value("skill_dim", "rsd", "cheetah")


def test_methods_read_the_resolved_values():
    torch.manual_seed(0)
    cfg = resolve(make_config("cpu", "rsd", "pointmaze-large", hidden_dim=16))
    method = make_method("rsd", cfg, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    assert math.isclose(method.dual.value().item(), 20.0, rel_tol=1e-6)
    assert method.grad_clip == 3.0


def test_an_unresolved_config_is_refused():
    from types import SimpleNamespace

    raw = SimpleNamespace(**(DEFAULTS | {"grad_clip_norm": None, "lr_phi": 1e-3}))
    with pytest.raises(ValueError, match="grad_clip_norm is still auto"):
        make_method("metra", raw, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    with pytest.raises(ValueError, match="grad_clip_norm is still auto"):
        SAC(raw, OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu")
    assert resolved(SimpleNamespace(grad_clip_norm=0.0), "grad_clip_norm") == 0.0


@pytest.mark.parametrize("method", ["metra", "lsd", "diayn", "dads"])
def test_baselines_learn_phi_at_their_own_authors_rate_only_when_asked(method):
    assert resolve(make_config("cpu", method, "pointmaze-large")).lr_phi == 1e-3  # shared with RSD
    own = resolve(make_config("cpu", method, "pointmaze-large", baseline_settings="own"))
    assert own.lr_phi == 1e-4  # METRA's code: common_lr
    explicit = resolve(make_config("cpu", method, "pointmaze-large", baseline_settings="own", lr_phi=3e-4))
    assert explicit.lr_phi == 3e-4


def test_rsd_ignores_baseline_settings():
    assert resolve(make_config("cpu", "rsd", "pointmaze-large", baseline_settings="own")).lr_phi == 1e-3
