"""A stand-in for ``rsd.config.TrainConfig`` (same attribute names) and random batches for the training tests."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import torch

from rsd.batch import Batch
from rsd.config import AUTO_MARKERS, auto_value, make_config, to_dict

#: The authors' preset with tiny networks and batches: every TrainConfig field, so the methods and SAC read
#: the same names and defaults they read in a run.
DEFAULTS: dict[str, Any] = {**to_dict(make_config("authors", "rsd", "pointmaze-large")), "batch_size": 32,
                            "hidden_dim": 16}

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
