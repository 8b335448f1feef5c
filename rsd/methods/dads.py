"""DADS (Sharma et al., 2020) as in METRA's ``iod/dads.py`` (docs/reference.md §9.2).

Skill dynamics q(Δs | s, z) is a Gaussian with fixed std 1 over the BatchNorm-normalised state change; its
input state and its target pass through BatchNorm layers (momentum 0.01; the target one non-affine) that are in
train mode only during the skill-dynamics update. The input BatchNorm is affine, but its scale/shift are not in
the authors' optimiser (it holds only the skill-dynamics network), so they stay at 1/0: we keep them frozen.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from rsd.batch import Batch
from rsd.config import resolved
from rsd.dists import unit_normal_log_prob
from rsd.methods.base import Method, gaussian_skills
from rsd.nets import MLP, Encoder
from rsd.optim import adam

BATCHNORM_MOMENTUM = 0.01
LOG_RATIO_CLIP = 50.0
# Rows per skill-dynamics forward when scoring the L alternative skills (bounds the activation memory).
ALT_CHUNK_ROWS = 32768


def dads_reward(log_q: Tensor, alt_log_q: Tensor) -> Tensor:
    """log(L+1) − log(1 + Σ_l exp(clip(log q(Δ|s,z_l) − log q(Δ|s,z), −50, 50))); ``alt_log_q`` [L, B] → [B]
    (seeds stacked: [n, L, B] → [n, B])."""
    n_alt = alt_log_q.shape[-2]
    ratio = torch.clamp(alt_log_q - log_q.unsqueeze(-2), -LOG_RATIO_CLIP, LOG_RATIO_CLIP)
    return math.log(n_alt + 1) - torch.log(1.0 + torch.exp(ratio).sum(dim=-2))


def masked_mean(values: Tensor, dones: Tensor) -> Tensor:
    """Mean over the non-terminal transitions of the last axis (``Σ v·(1−d) / (Σ(1−d) + 1e-12)``, as the
    authors)."""
    mask = 1.0 - dones
    return (values * mask).sum(-1) / (mask.sum(-1) + 1e-12)


class DADS(Method):
    """Skill-dynamics training in :meth:`update_representation`; z ~ N(0, I); L = ``cfg.dads_alt_skills``."""

    name = "dads"

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        super().__init__(cfg, obs_dim, action_dim, skill_dim, device)
        self.skill_dynamics: MLP = self._register(
            "skill_dynamics",
            MLP(
                obs_dim + skill_dim,
                obs_dim,
                cfg.hidden_dim,
                cfg.hidden_layers,
                torch.relu,
                nn.init.xavier_uniform_,
                nn.init.xavier_uniform_,
            ),
        )
        input_norm = nn.BatchNorm1d(obs_dim, momentum=BATCHNORM_MOMENTUM)
        input_norm.requires_grad_(False)
        self.input_norm: nn.BatchNorm1d = self._register("input_norm", input_norm.eval())
        self.target_norm: nn.BatchNorm1d = self._register(
            "target_norm", nn.BatchNorm1d(obs_dim, momentum=BATCHNORM_MOMENTUM, affine=False).eval()
        )
        # φ is built but never trained by DADS (as in the authors' code); it only backs represent().
        self.encoder: Encoder = self._register(
            "encoder", Encoder(obs_dim, skill_dim, cfg.hidden_dim, cfg.hidden_layers)
        )
        self.sd_params = list(self.skill_dynamics.parameters())
        # The authors give the skill dynamics the φ learning rate (--lr_te).
        self.optimizers["skill_dynamics"] = adam(self.sd_params, resolved(cfg, "lr_phi"))
        self.n_alt = int(cfg.dads_alt_skills)

    def prior_skills(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return gaussian_skills(n, self.skill_dim, rng)

    def _predict(self, obs_normed: Tensor, skills: Tensor) -> Tensor:
        with self.autocast():
            return self.skill_dynamics(torch.cat([obs_normed, skills], dim=-1))

    def _normalise(self, batch: Batch) -> tuple[Tensor, Tensor]:
        return self.input_norm(batch.obs), self.target_norm(batch.next_obs - batch.obs)

    #: Every step below works over the last two axes (rows, features), so it runs on seeds stacked as well.
    stackable = True

    def representation_step(self, batch: Batch) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        self.input_norm.train()
        self.target_norm.train()
        try:
            obs_normed, target = self._normalise(batch)
            log_q = unit_normal_log_prob(target, self._predict(obs_normed, batch.skills))
        finally:
            self.input_norm.eval()
            self.target_norm.eval()
        loss = -masked_mean(log_q, batch.dones)
        self._gradient_step(self.optimizers["skill_dynamics"], loss, self.sd_params)
        return {"skill_dynamics": loss}, {"sd_log_q": log_q.detach().mean(-1)}

    @torch.no_grad()
    def rewards(self, batch: Batch) -> Tensor:
        obs_normed, target = self._normalise(batch)
        log_q = unit_normal_log_prob(target, self._predict(obs_normed, batch.skills))
        n = obs_normed.shape[-2]
        lead = obs_normed.shape[:-2]  # () for a single run, (seeds,) stacked
        # Row l·B + b pairs transition b with alternative skill l (the authors' layout).
        alt_skills = self.standard_normal((*lead, self.n_alt * n, self.skill_dim))
        obs_rep = obs_normed.repeat(*([1] * len(lead)), self.n_alt, 1)
        target_rep = target.repeat(*([1] * len(lead)), self.n_alt, 1)
        alt_log_q = torch.cat(
            [
                unit_normal_log_prob(
                    target_rep[..., i : i + ALT_CHUNK_ROWS, :],
                    self._predict(obs_rep[..., i : i + ALT_CHUNK_ROWS, :], alt_skills[..., i : i + ALT_CHUNK_ROWS, :]),
                )
                for i in range(0, self.n_alt * n, ALT_CHUNK_ROWS)
            ],
            dim=-1,
        ).unflatten(-1, (self.n_alt, n))
        return dads_reward(log_q, alt_log_q)

    @torch.no_grad()
    def represent(self, obs: Tensor) -> Tensor:
        """φ(s) of the (untrained) encoder, as the authors' DADS keeps one; see ``skill_dynamics_mean``."""
        with self.autocast():
            return self.encoder.mean(obs)

    @torch.no_grad()
    def skill_dynamics_mean(self, obs: Tensor, skills: Tensor) -> Tensor:
        """Predicted mean state change in raw units: μ·σ_target + mean_target (for zero-shot skill choice)."""
        mu = self._predict(self.input_norm(obs), skills)
        var = self.target_norm.running_var
        mean = self.target_norm.running_mean
        assert var is not None and mean is not None
        return mu * torch.sqrt(var + self.target_norm.eps) + mean
