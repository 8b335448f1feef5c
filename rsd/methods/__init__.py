"""Skill-discovery methods behind one interface (:class:`rsd.methods.base.Method`), chosen by name."""

from __future__ import annotations

from typing import Any

import torch

from rsd.config import METHODS
from rsd.methods.base import Method
from rsd.methods.dads import DADS
from rsd.methods.diayn import DIAYN
from rsd.methods.lsd import LSD
from rsd.methods.metra import METRA
from rsd.methods.rsd import RSD, RSDDiscrete

_CLASSES: dict[str, type[Method]] = {"rsd": RSD, "metra": METRA, "lsd": LSD, "diayn": DIAYN, "dads": DADS}
assert tuple(_CLASSES) == METHODS, "rsd.config.METHODS names the methods; each has its class here"


def make_method(
    name: str, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str
) -> Method:
    """The method called ``name`` (one of :data:`METHODS`)."""
    try:
        cls = _CLASSES[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; expected one of {', '.join(METHODS)}") from None
    if name == "rsd" and cfg.skill_type == "discrete":
        cls = RSDDiscrete
    return cls(cfg, obs_dim, action_dim, skill_dim, device)


__all__ = [
    "DADS",
    "DIAYN",
    "LSD",
    "METHODS",
    "METRA",
    "RSD",
    "RSDDiscrete",
    "Method",
    "make_method",
]
