"""The generator tests' configuration: the authors' preset (its generator fields are what SkillGenerator reads)."""

from __future__ import annotations

from typing import Any

from rsd.config import TrainConfig, make_config


def make_cfg(**overrides: Any) -> TrainConfig:
    """The authors' preset for RSD on pointmaze with ``overrides`` (the generator's own defaults: α₁ 10, α₂ 3,
    l 20, stage = 3·|P_z| epochs)."""
    return make_config("authors", "rsd", "pointmaze-large", **overrides)
