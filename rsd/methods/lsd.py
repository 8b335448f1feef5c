"""LSD (Park et al., ICLR 2022) via METRA's flags ``--dual_reg 0 --spectral_normalization 1`` (docs/reference.md §9.2)."""

from __future__ import annotations

from typing import Any

import torch

from rsd.methods.metra import METRA

# The authors' φ step calls φ on s and on s′ separately, and so does the reward recompute: two forwards in
# training mode, one power iteration each, with the same weights. We batch s and s′ into one forward, so each
# forward runs two iterations to keep the authors' count per gradient step.
POWER_ITERATIONS_PER_FORWARD = 2


class LSD(METRA):
    """METRA's inner-product objective without the constraint; φ Lipschitz via spectral normalisation on
    every linear layer (mean and std nets) when ``cfg.lsd_spectral_norm``; unit-vector skills."""

    name = "lsd"
    dual_constraint = False

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        self.spectral_norm = bool(cfg.lsd_spectral_norm)
        super().__init__(cfg, obs_dim, action_dim, skill_dim, device)
        self.encoder.set_power_iterations(POWER_ITERATIONS_PER_FORWARD)
