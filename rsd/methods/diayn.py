"""DIAYN (Eysenbach et al., 2019) via METRA's flags ``--inner 0 --unit_length 0 --dual_reg 0`` (docs/reference.md §9.2)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from rsd.batch import Batch
from rsd.config import resolved
from rsd.dists import diagonal_normal_log_prob
from rsd.methods.base import Method, gaussian_skills, one_hot_skills
from rsd.nets import Encoder
from rsd.optim import adam


class DIAYN(Method):
    """φ is a Gaussian discriminator q(z | s′) with a learned state-dependent std; φ minimises −log q(z|s′),
    the reward is log q(z|s′) (no −log p(z) constant); z ~ N(0, I)."""

    name = "diayn"

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        super().__init__(cfg, obs_dim, action_dim, skill_dim, device)
        self.encoder: Encoder = self._register(
            "encoder", Encoder(self.obs_features, skill_dim, cfg.hidden_dim, cfg.hidden_layers, front=self.obs_front)
        )
        self.phi_params = list(self.encoder.parameters())
        self.optimizers["phi"] = adam(self.phi_params, resolved(cfg, "lr_phi"))

    def prior_skills(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.discrete:
            return one_hot_skills(n, self.skill_dim, rng)
        return gaussian_skills(n, self.skill_dim, rng)

    def _log_q(self, batch: Batch) -> Tensor:
        with self.autocast():
            mean, log_std = self.encoder(batch.next_obs)
        if self.discrete:
            # METRA's discrete DIAYN: the mean is the logits of a categorical q(z | s'), log q = −cross-entropy,
            # written over the last axis (the values of F.cross_entropy, which takes its classes on axis 1).
            log_p = mean.float().log_softmax(dim=-1)
            return log_p.gather(-1, batch.skills.argmax(dim=-1, keepdim=True)).squeeze(-1)
        return diagonal_normal_log_prob(batch.skills, mean, log_std)

    #: Every loss is a mean over the last (batch) axis, so the step runs on seeds stacked as well.
    stackable = True

    def representation_step(self, batch: Batch) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        log_q = self._log_q(batch)
        loss_phi = -log_q.mean(-1)
        self._gradient_step(self.optimizers["phi"], loss_phi, self.phi_params)
        return {"phi": loss_phi}, {"log_q": log_q.detach().mean(-1)}

    @torch.no_grad()
    def rewards(self, batch: Batch) -> Tensor:
        return self._log_q(batch)

    @torch.no_grad()
    def represent(self, obs: Tensor) -> Tensor:
        """The discriminator mean φ(s)."""
        with self.autocast():
            return self.encoder.mean(obs)
