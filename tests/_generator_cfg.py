"""What the generator tests share: their configuration (the authors' preset, whose generator fields are what
SkillGenerator reads), a regret that rewards the first coordinate, and members placed by hand."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rsd.config import TrainConfig, make_config


def make_cfg(**overrides: Any) -> TrainConfig:
    """The authors' preset for RSD on pointmaze with ``overrides`` (the generator's own defaults: α₁ 10, α₂ 3,
    l 20, stage = 3·|P_z| epochs)."""
    return make_config("authors", "rsd", "pointmaze-large", **overrides)


def first_coordinate(z: torch.Tensor) -> torch.Tensor:
    """A regret that grows with the skill's first coordinate."""
    return z[:, 0]


def place_members(gen: Any, means: Any, sigma: float = 0.1) -> list[int]:
    """Add members whose component means (tanh of the pre-tanh mean) are `means`; their ids."""
    ids = []
    for m in means:
        new_id = gen._add_member(np.arctanh(np.asarray(m, dtype=np.float64)), np.full(gen.skill_dim, sigma))
        assert new_id is not None
        ids.append(new_id)
    return ids
