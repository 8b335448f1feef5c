"""A stand-in for TrainConfig with just the fields SkillGenerator reads (defaults = authors' preset)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass
class GeneratorCfg:
    trajectories_per_epoch: int = 16
    gen_lr: float = 3e-2
    gen_steps: int = 100
    gen_init_std: float = 0.3
    gen_std_min: float = 0.1
    gen_std_max: float = 0.5
    gen_grad_clip: float = 3.0
    gen_value_samples: int = 3
    gen_kl_weight: float = 10.0
    gen_conf_weight: float = 3.0
    population_size: int = 20
    stage_repeat: int = 3
    dedup_threshold: float = 0.1
    min_weight_factor: float = 0.1
    kl_mode: str = "authors"
    confidence_mode: str = "chunked"
    stage_rule: str = "authors"
    fixed_stage_epochs: int = 50
    explore_type: str = "generator"


def make_cfg(**overrides: Any) -> GeneratorCfg:
    return dataclasses.replace(GeneratorCfg(), **overrides)
