"""METRA (Park et al., ICLR 2024) as run by the RSD comparison (docs/reference.md §9.1)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from rsd.batch import Batch
from rsd.config import resolved
from rsd.methods.base import Method, one_hot_skills, unit_vector_skills, zero_centred
from rsd.nets import Encoder
from rsd.optim import Scalar, adam


def inner_product_reward(phi_s: Tensor, phi_next: Tensor, skills: Tensor) -> Tensor:
    """r = (φ(s′) − φ(s))ᵀ z, [B]."""
    return ((phi_next - phi_s) * skills).sum(dim=-1)


def metra_constraint(phi_s: Tensor, phi_next: Tensor, dual_slack: float) -> Tensor:
    """c = min(1 − mean_dims((φ(s′) − φ(s))²), ε): the mean over the d dims, i.e. ‖Δφ‖² ≤ d, [B]."""
    return torch.clamp(1.0 - (phi_next - phi_s).square().mean(dim=-1), max=dual_slack)


def metra_phi_loss(reward: Tensor, constraint: Tensor, lam: Tensor) -> Tensor:
    """−mean(r + λ̄·c) over the last axis, λ detached (φ's loss; a single run's [B], seeds together [n, B])."""
    return -(reward + lam.detach() * constraint).mean(-1)


def metra_metrics(loss_phi: Tensor, reward: Tensor, dual: tuple[Tensor, Tensor, Tensor] | None = None
                  ) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """(losses, extras) of one METRA representation step, as ``finalize_metrics`` takes them; ``dual`` is
    (λ's loss, λ, the constraint's mean), None without the dual (LSD: the φ loss and ``phi_reward`` only)."""
    extras = {"phi_reward": reward.detach().mean(-1)}
    if dual is None:
        return {"phi": loss_phi}, extras
    loss_lambda, lam, constraint_mean = dual
    return {"phi": loss_phi, "lambda": loss_lambda}, extras | {"lambda": lam, "constraint": constraint_mean}


class METRA(Method):
    """φ maximises mean(r + λ̄·c); log λ minimises log λ · mean(c̄) (docs/reference.md §5.1); unit-vector skills."""

    name = "metra"
    spectral_norm = False
    dual_constraint = True

    @property
    def pairs_phi(self) -> bool:  # type: ignore[override]
        # spectral-norm layers (LSD) run a power iteration per forward: they take the plain forward
        return not self.spectral_norm

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        super().__init__(cfg, obs_dim, action_dim, skill_dim, device)
        self.encoder: Encoder = self._register(
            "encoder",
            Encoder(self.obs_features, skill_dim, cfg.hidden_dim, cfg.hidden_layers, spectral_norm=self.spectral_norm,
                    front=self.obs_front),
        )
        self.phi_params = list(self.encoder.parameters())
        self.optimizers["phi"] = adam(self.phi_params, resolved(cfg, "lr_phi"))
        if self.dual_constraint:
            self.dual: Scalar = self._register("dual", Scalar(float(resolved(cfg, "dual_lambda_init"))))
            self.optimizers["dual"] = adam(self.dual.parameters(), cfg.lr_dual)

    def prior_skills(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.discrete:
            return one_hot_skills(n, self.skill_dim, rng)
        return unit_vector_skills(n, self.skill_dim, rng)

    def _directions(self, skills: Tensor) -> Tensor:
        """z of the inner product: the skill itself, or METRA's zero-centred one-hot for discrete skills."""
        return zero_centred(skills) if self.discrete else skills

    def _phi_pair(self, batch: Batch) -> tuple[Tensor, Tensor]:
        with self.autocast():
            return self.encoder.mean_pair(batch.obs, batch.next_obs, paired=self.paired())

    #: Every step below reduces over the last (batch) axis only, so it runs on seeds stacked as well (LSD's
    #: spectral-norm layers included: rsd.ensemble.EnsembleSpectralLinear).
    stackable = True

    def representation_step(self, batch: Batch) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        phi_s, phi_next = self._phi_pair(batch)
        reward = inner_product_reward(phi_s, phi_next, self._directions(batch.skills))
        if not self.dual_constraint:
            loss_phi = -reward.mean(-1)
            self._gradient_step(self.optimizers["phi"], loss_phi, self.phi_params)
            return metra_metrics(loss_phi, reward)

        constraint = metra_constraint(phi_s, phi_next, self.cfg.dual_slack)
        lam = self.dual.value()
        loss_phi = metra_phi_loss(reward, constraint, lam)
        self._gradient_step(self.optimizers["phi"], loss_phi, self.phi_params)

        constraint_mean = constraint.detach().mean(-1)
        loss_lambda = self.dual.log * constraint_mean
        self._gradient_step(self.optimizers["dual"], loss_lambda, [self.dual.log])
        return metra_metrics(loss_phi, reward, (loss_lambda, lam, constraint_mean))

    @torch.no_grad()
    def rewards(self, batch: Batch) -> Tensor:
        phi_s, phi_next = self._phi_pair(batch)
        return inner_product_reward(phi_s, phi_next, self._directions(batch.skills))

    @torch.no_grad()
    def represent(self, obs: Tensor) -> Tensor:
        was_training = self.encoder.training
        # eval: a query must not advance LSD's power iteration.
        self.encoder.eval()
        try:
            with self.autocast():
                return self.encoder.mean(obs)
        finally:
            self.encoder.train(was_training)
