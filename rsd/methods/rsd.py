"""RSD's bounded representation, φ objective with dual constraint and goal-distance reward (docs/reference.md §4–§6.1)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from rsd.batch import Batch
from rsd.config import resolved
from rsd.methods.base import Method, unit_vector_skills
from rsd.methods.metra import METRA
from rsd.nets import Encoder
from rsd.optim import Scalar, adam

DIRECTION_EPS = 1e-8


def psi(phi: Tensor, max_path_length: int) -> Tensor:
    """ψ = tanh(2φ/T) (docs/reference.md §4)."""
    return torch.tanh((2.0 / max_path_length) * phi)


def rsd_phi_terms(
    psi_s: Tensor, psi_next: Tensor, psi_0: Tensor, skills: Tensor, max_path_length: int, dual_slack: float,
    step_scale: float = 1.0, toward: str = "goal",
) -> dict[str, Tensor]:
    """Per-transition terms of the φ objective (docs/reference.md §5), each [B].

    ``direction``: (ψ_s′ − ψ_s)·u with u = (z − ψ_s)/(‖z − ψ_s‖ + 1e-8) computed from a *detached* ψ_s (``toward``
    = goal, the paper's and the authors'), or u = z/(‖z‖ + 1e-8) (``toward`` = skill: METRA's direction, which
    does not depend on where ψ_s is; a diagnostic switch, docs/results.md);
    ``constraint``: min(c/T − ‖ψ_s − ψ_s′‖, ε/T) with c = ``step_scale`` (1 in the paper and the authors'
    code); ``centring``: −‖ψ_0‖.
    """
    to_goal = skills - psi_s.detach() if toward == "goal" else skills
    u = to_goal / (torch.linalg.vector_norm(to_goal, dim=-1, keepdim=True) + DIRECTION_EPS)
    step = psi_next - psi_s
    direction = (step * u).sum(dim=-1)
    step_len = torch.linalg.vector_norm(step, dim=-1)
    constraint = torch.clamp(step_scale / max_path_length - step_len, max=dual_slack / max_path_length)
    centring = -torch.linalg.vector_norm(psi_0, dim=-1)
    return {"direction": direction, "constraint": constraint, "centring": centring, "step_len": step_len}


def rsd_phi_objective(terms: dict[str, Tensor], lam: Tensor, centring_weight: float) -> Tensor:
    """J_φ = mean[direction + λ̄·constraint + w·centring] with λ̄ detached (maximised), over the last axis (a single
    run's [B]; seeds trained together, [n, B] with λ [n, 1])."""
    per = terms["direction"] + lam.detach() * terms["constraint"] + centring_weight * terms["centring"]
    return per.mean(-1)


def rsd_metrics(loss_phi: Tensor, loss_lambda: Tensor, lam: Tensor, constraint_mean: Tensor,
                terms: dict[str, Tensor]) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """(losses, extras) of one RSD representation step, as ``finalize_metrics`` takes them; means over the last
    axis."""
    return ({"phi": loss_phi, "lambda": loss_lambda},
            {"lambda": lam, "constraint": constraint_mean, "direction": terms["direction"].detach().mean(-1),
             "centring": terms["centring"].detach().mean(-1), "step_len": terms["step_len"].detach().mean(-1)})


def rsd_reward(
    psi_s: Tensor, psi_next: Tensor, skills: Tensor, max_path_length: int, max_step: int, step_scale: float = 1.0
) -> Tensor:
    """r = (1/δ)·clip(‖z − ψ_s‖ − ‖z − ψ_s′‖, −kδ, kδ), δ = c/T, c = ``step_scale`` (1 in docs/reference.md
    §6.1), [B]: δ is the constraint's step, so a step at the bound earns reward 1 whatever c is."""
    delta = step_scale / max_path_length
    progress = torch.linalg.vector_norm(skills - psi_s, dim=-1) - torch.linalg.vector_norm(
        skills - psi_next, dim=-1
    )
    return (1.0 / delta) * torch.clamp(progress, min=-max_step * delta, max=max_step * delta)


class RSD(Method):
    name = "rsd"
    pairs_phi = True

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        super().__init__(cfg, obs_dim, action_dim, skill_dim, device)
        self.encoder: Encoder = self._register(
            "encoder", Encoder(self.obs_features, skill_dim, cfg.hidden_dim, cfg.hidden_layers, front=self.obs_front)
        )
        self.dual: Scalar = self._register("dual", Scalar(float(resolved(cfg, "dual_lambda_init"))))
        # Only the mean network is trained; the std net never gets a gradient (docs/reference.md §2).
        self.phi_params = list(self.encoder.parameters())
        self.optimizers["phi"] = adam(self.phi_params, resolved(cfg, "lr_phi"))
        self.optimizers["dual"] = adam(self.dual.parameters(), cfg.lr_dual)

    def prior_skills(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Unit vectors: RSD's skills before the buffer is ready (the generator takes over later, docs/reference.md §7.4)."""
        return unit_vector_skills(n, self.skill_dim, rng)

    def _psi(self, obs: Tensor) -> Tensor:
        with self.autocast():
            phi = self.encoder.mean(obs)
        return psi(phi, self.cfg.max_path_length)

    stackable = True

    def representation_step(self, batch: Batch) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        cfg = self.cfg
        with self.autocast():
            phi_s, phi_next, phi_0 = self.encoder.mean_pair(batch.obs, batch.next_obs, batch.s0, self.paired())
        psi_s, psi_next, psi_0 = (psi(p, cfg.max_path_length) for p in (phi_s, phi_next, phi_0))
        terms = rsd_phi_terms(
            psi_s, psi_next, psi_0, batch.skills, cfg.max_path_length, cfg.dual_slack, cfg.repr_step_scale,
            cfg.repr_direction,
        )
        lam = self.dual.value()
        loss_phi = -rsd_phi_objective(terms, lam, cfg.centring_weight)
        self._gradient_step(self.optimizers["phi"], loss_phi, self.phi_params)

        constraint = terms["constraint"].detach().mean(-1)
        loss_lambda = self.dual.log * constraint
        self._gradient_step(self.optimizers["dual"], loss_lambda, [self.dual.log])
        return rsd_metrics(loss_phi, loss_lambda, lam, constraint, terms)

    @torch.no_grad()
    def rewards(self, batch: Batch) -> Tensor:
        with self.autocast():
            phi_s, phi_next = self.encoder.mean_pair(batch.obs, batch.next_obs, paired=self.paired())
        t = self.cfg.max_path_length
        return rsd_reward(
            psi(phi_s, t), psi(phi_next, t), batch.skills, t, self.cfg.repr_max_step, self.cfg.repr_step_scale
        )

    @torch.no_grad()
    def represent(self, obs: Tensor) -> Tensor:
        return self._psi(obs)


class RSDDiscrete(METRA):
    """RSD with one-hot skills (the paper's kitchen experiment). As in the authors' ``iod/RSD.py`` with
    ``--discrete 1``, φ, its dual constraint and the reward are METRA's discrete formulas (zero-centred one-hot
    in the inner product, docs/reference.md §9.4); what makes it RSD is the skill generator
    (:class:`rsd.methods.discrete_generator.DiscreteSkillGenerator`), built beside it by ``rsd.agent``."""

    name = "rsd"
