"""A stand-in for ``rsd.config.TrainConfig`` (same attribute names) and random batches for the training tests."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import torch

from rsd.batch import Batch
from rsd.config import AUTO_MARKERS, auto_value

DEFAULTS: dict[str, Any] = dict(
    env="pointmaze-large",
    method="rsd",
    seed=0,
    device="cpu",
    precision="fp32",
    bf16_representation=False,
    bf16_paired_phi=True,
    max_path_length=300,
    trajectories_per_epoch=16,
    grad_steps_per_epoch=150,
    batch_size=32,
    hidden_dim=16,
    hidden_layers=2,
    skill_dim=0,
    lr_policy=1e-4,
    lr_q=1e-4,
    lr_alpha=1e-4,
    lr_phi=1e-3,
    lr_dual=1e-4,
    gamma=0.99,
    tau=0.005,
    alpha_init=0.01,
    target_entropy_coef=1.0,
    grad_clip_norm=-1.0,
    dual_lambda_init=0.0,
    dual_slack=1e-3,
    repr_max_step=300,
    repr_step_scale=1.0,
    centring_weight=1.0,
    dads_alt_skills=100,
    lsd_spectral_norm=True,
    baseline_settings="shared",
    skill_type="continuous",
)

OBS_DIM = 5
ACTION_DIM = 2
SKILL_DIM = 3


def make_cfg(**overrides: Any) -> SimpleNamespace:
    """The DEFAULTS with ``overrides``; "auto" values resolved as rsd.config.resolve does (by cfg.method)."""
    unknown = set(overrides) - set(DEFAULTS)
    if unknown:
        raise KeyError(f"unknown config fields {sorted(unknown)}")
    values = DEFAULTS | overrides
    for name, marker in AUTO_MARKERS.items():
        if values[name] == marker:
            values[name] = auto_value(name, values["method"], values["env"], values["baseline_settings"])
    return SimpleNamespace(**values)


def random_batch(
    n: int = 32,
    obs_dim: int = OBS_DIM,
    action_dim: int = ACTION_DIM,
    skill_dim: int = SKILL_DIM,
    seed: int = 0,
    done_every: int = 8,
) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, obs_dim, generator=g)
    dones = torch.zeros(n)
    dones[done_every - 1 :: done_every] = 1.0
    return Batch(
        obs=obs,
        next_obs=obs + 0.1 * torch.randn(n, obs_dim, generator=g),
        actions=torch.rand(n, action_dim, generator=g) * 2 - 1,
        skills=torch.randn(n, skill_dim, generator=g),
        s0=torch.randn(n, obs_dim, generator=g),
        dones=dones,
    )
