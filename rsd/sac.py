"""Soft actor-critic on skill-conditioned inputs ``[s, z]``, shared by every method (docs/reference.md §6.2, §7.6).

One :meth:`SAC.update` is, in the authors' order: critic (target with the ``(1 − done)`` mask, min of the
target Qs, α detached, ½·MSE + ½·MSE under one optimiser) → actor (online Qs, reparameterised TanhNormal) →
temperature (H̄ = −A/2 · ``target_entropy_coef``, using the actor step's log-probs) → Polyak update of the
target Qs with τ. Every step is clipped at the effective global-norm clip (RSD: 3; baselines: off).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn

from rsd.batch import Batch
from rsd.config import resolved
from rsd.dists import tanh_normal_log_prob
from rsd.nets import TanhGaussianPolicy, TwinQ, autocast, observation_front
from rsd.optim import adam, finalize_metrics, gradient_step


def soft_target(
    rewards: Tensor,
    dones: Tensor,
    target_q1: Tensor,
    target_q2: Tensor,
    next_log_pi: Tensor,
    alpha: Tensor,
    gamma: float,
) -> Tensor:
    """y = r + (1 − done)·γ·(min(Q̄1, Q̄2)(s′, a′) − α·log π(a′|s′)); ``done`` is 1 on every path's last step
    (time limit treated as terminal, docs/reference.md §3), so the final transition never bootstraps."""
    return rewards + (torch.minimum(target_q1, target_q2) - alpha * next_log_pi) * gamma * (1.0 - dones)


def critic_loss(q1: Tensor, q2: Tensor, target: Tensor) -> Tensor:
    """½·MSE(Q1, y) + ½·MSE(Q2, y) over the last axis (a single run's [B]; seeds trained together, [n, B])."""
    return 0.5 * (q1 - target).square().mean(-1) + 0.5 * (q2 - target).square().mean(-1)


def actor_loss(alpha: Tensor, log_pi: Tensor, q1: Tensor, q2: Tensor) -> Tensor:
    """mean(α·log π(a|s) − min(Q1, Q2)(s, a)) over the last axis, α detached, a reparameterised."""
    return (alpha * log_pi - torch.minimum(q1, q2)).mean(-1)


def temperature_loss(log_alpha: Tensor, log_pi: Tensor, target_entropy: float) -> Tensor:
    """−mean(log α · (log π + H̄)) over the last axis, with the actor step's log-probs detached."""
    return -(log_alpha * (log_pi.detach() + target_entropy)).mean(-1)


def update_metrics(loss_q: Tensor, loss_pi: Tensor, loss_alpha: Tensor, log_alpha: Tensor, q1: Tensor,
                   log_pi: Tensor, rewards: Tensor) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """(losses, extras) of one SAC iteration, as ``finalize_metrics`` takes them: the metric names a run logs
    (``loss_q``, ``loss_pi``, ``loss_alpha``, ``alpha``, ``q_mean``, ``log_pi``, ``reward_mean``), means over the
    last axis."""
    return ({"q": loss_q, "pi": loss_pi, "alpha": loss_alpha},
            {"alpha": log_alpha.detach().exp(), "q_mean": q1.detach().mean(-1), "log_pi": log_pi.detach().mean(-1),
             "reward_mean": rewards.mean(-1)})


def estimate_value(
    policy: TanhGaussianPolicy,
    q: TwinQ,
    log_alpha: Tensor,
    s0: Tensor,
    skills: Tensor,
    n_samples: int,
    precision: str,
) -> Tensor:
    """V(z) = mean over ``n_samples`` a ~ π(·|[s0,z]) of min(Q1,Q2)([s0,z],a) − α·log π(a|[s0,z]) (docs/reference.md §7.6).

    ``s0`` is ``[obs_dim]``, ``[1, obs_dim]`` or ``[B, obs_dim]``; ``skills`` ``[B, d]``; returns ``[B]``.
    Actions are plain (non-reparameterised) samples and their log-prob is recomputed from the action, as in
    the authors' ``EstimateValue`` (garage ``TanhNormal.sample`` + ``log_prob`` without the pre-tanh value).
    """
    n_skills = skills.shape[0]
    s0 = s0.reshape(-1, s0.shape[-1])
    if s0.shape[0] == 1:
        s0 = s0.expand(n_skills, -1)
    x = torch.cat([s0, skills.to(s0.dtype)], dim=-1)
    with torch.no_grad(), autocast(precision, x.device):
        mean, log_std = policy(x)
        noise = torch.randn((n_samples, *mean.shape), device=mean.device, dtype=mean.dtype)
        actions = torch.tanh(mean + noise * torch.exp(log_std))  # [n, B, A]
        log_probs = tanh_normal_log_prob(actions, mean, log_std)  # [n, B]
        q1, q2 = q(x.repeat(n_samples, 1), actions.reshape(n_samples * n_skills, -1))
        values = torch.minimum(q1, q2) - log_alpha.exp() * log_probs.reshape(-1)
        return values.view(n_samples, n_skills).mean(dim=0)


class SACSnapshot:
    """A frozen copy of π, Q1, Q2 and log α (no target Qs) for the previous-stage value V_last (docs/reference.md §7.3)."""

    def __init__(self, policy: TanhGaussianPolicy, q: TwinQ, log_alpha: Tensor, precision: str):
        self.policy = copy.deepcopy(policy).requires_grad_(False)
        self.q = copy.deepcopy(q).requires_grad_(False)
        self.log_alpha = log_alpha.detach().clone()
        self.precision = precision

    def value(self, s0: Tensor, skills: Tensor, n_samples: int) -> Tensor:
        # fp32 under every precision, as SAC.value: the regret is a difference of two such values.
        return estimate_value(self.policy, self.q, self.log_alpha, s0, skills, n_samples, "fp32")

    def state_dict(self) -> dict[str, Any]:
        return {"policy": self.policy.state_dict(), "q": self.q.state_dict(), "log_alpha": self.log_alpha.clone()}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        self.policy.load_state_dict(d["policy"])
        self.q.load_state_dict(d["q"])
        self.log_alpha = d["log_alpha"].to(self.log_alpha.device)


class SAC:
    def __init__(self, cfg: Any, obs_dim: int, skill_dim: int, action_dim: int, device: torch.device | str):
        self.cfg = cfg
        self.device = torch.device(device)
        # Pixel observations: the policy and each Q have their own CNN in front (rsd.nets.observation_front).
        features, front = observation_front(cfg.obs_type, obs_dim, cfg.frame_stack)
        in_dim = features + skill_dim
        self.policy = TanhGaussianPolicy(in_dim, action_dim, cfg.hidden_dim, cfg.hidden_layers, front).to(self.device)
        self.q = TwinQ(in_dim, action_dim, cfg.hidden_dim, cfg.hidden_layers, front).to(self.device)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.alpha_init), device=self.device))
        self.target_entropy = -action_dim / 2.0 * cfg.target_entropy_coef
        self.gamma = float(cfg.gamma)
        self.tau = float(cfg.tau)
        self.grad_clip = float(resolved(cfg, "grad_clip_norm"))
        self._q_params: list[Tensor] = list(self.q.parameters())
        self._q_target_params: list[Tensor] = list(self.q_target.parameters())
        self._pi_params: list[Tensor] = list(self.policy.parameters())
        self.opt_q = adam(self._q_params, cfg.lr_q)
        self.opt_pi = adam(self._pi_params, cfg.lr_policy)
        self.opt_alpha = adam([self.log_alpha], cfg.lr_alpha)

    def _autocast(self) -> Any:
        return autocast(self.cfg.precision, self.device)

    @torch.no_grad()
    def act(self, obs: Tensor, skills: Tensor, deterministic: bool) -> Tensor:
        """Actions in [-1, 1] for ``[obs, skills]``: tanh(mean) if deterministic, else a sample.

        Always fp32, also under ``precision=bf16``: a collection step is one 16-row forward, where autocast
        only adds the per-call conversion of every weight to bf16 (measured per call, 16 rows: 2×256 fp32
        118 µs vs bf16 autocast 228 µs; 2×1024 723 µs vs 818 µs). The policy is the same function either way.
        """
        x = torch.cat([obs, skills.to(obs.dtype)], dim=-1)
        return self.policy.mode(x) if deterministic else self.policy.sample(x)[0]

    def __call__(self, obs: Tensor, skills: Tensor, deterministic: bool) -> Tensor:
        """:meth:`act`, so that a SAC is an ``rsd.envs.collect.Policy``."""
        return self.act(obs, skills, deterministic)

    def update(self, batch: Batch, rewards: Tensor) -> dict[str, float]:
        """One SAC iteration on ``batch`` with intrinsic ``rewards`` [B]; metrics as Python floats."""
        return finalize_metrics(*self.update_parts(batch, rewards))

    def update_parts(self, batch: Batch, rewards: Tensor) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """The SAC iteration: critic → actor → α → Polyak; its losses and metrics (``update_metrics``).

        The one definition of the update: seeds trained together run this same code on their stacked networks
        (rsd.training.vectorised.StackedSAC, where every tensor has a leading seed axis and ``log_alpha`` is
        ``[n, 1]``), so each loss is a mean over the last axis.
        """
        x = torch.cat([batch.obs, batch.skills], dim=-1)
        x_next = torch.cat([batch.next_obs, batch.skills], dim=-1)
        alpha = self.log_alpha.detach().exp()

        loss_q, q1 = self._critic_step(batch, rewards, x, x_next, alpha)
        loss_pi, log_pi = self._actor_step(x, alpha)
        loss_alpha = temperature_loss(self.log_alpha, log_pi, self.target_entropy)
        self._gradient_step(self.opt_alpha, loss_alpha, [self.log_alpha])
        self._polyak()
        return update_metrics(loss_q, loss_pi, loss_alpha, self.log_alpha, q1, log_pi, rewards)

    def _gradient_step(self, optimizer: torch.optim.Optimizer, loss: Tensor, params: list[Tensor]) -> None:
        gradient_step(optimizer, loss, params, self.grad_clip)

    def _critic_step(
        self, batch: Batch, rewards: Tensor, x: Tensor, x_next: Tensor, alpha: Tensor
    ) -> tuple[Tensor, Tensor]:
        with torch.no_grad():
            with self._autocast():
                next_actions, next_log_pi = self.policy.sample(x_next)
                tq1, tq2 = self.q_target(x_next, next_actions)
            target = soft_target(rewards, batch.dones, tq1, tq2, next_log_pi, alpha, self.gamma)
        with self._autocast():
            q1, q2 = self.q(x, batch.actions)
        loss_q = critic_loss(q1, q2, target)
        self._gradient_step(self.opt_q, loss_q, self._q_params)
        return loss_q, q1

    def _actor_step(self, x: Tensor, alpha: Tensor) -> tuple[Tensor, Tensor]:
        # The actor needs ∂Q/∂a only: freezing the Q weights skips their weight-gradient GEMMs.
        self.q.requires_grad_(False)
        try:
            with self._autocast():
                actions, log_pi = self.policy.sample(x)
                q1, q2 = self.q(x, actions)
            loss_pi = actor_loss(alpha, log_pi, q1, q2)
            self._gradient_step(self.opt_pi, loss_pi, self._pi_params)
        finally:
            self.q.requires_grad_(True)
        return loss_pi, log_pi

    @torch.no_grad()
    def _polyak(self) -> None:
        torch._foreach_mul_(self._q_target_params, 1.0 - self.tau)
        torch._foreach_add_(self._q_target_params, self._q_params, alpha=self.tau)

    @torch.no_grad()
    def value(self, s0: Tensor, skills: Tensor, n_samples: int) -> Tensor:
        """V(z) with the current π, Q1, Q2, α (docs/reference.md §7.6), ``[B]``.

        Always fp32, also under ``precision=bf16``: RSD's regret is V_current − V_last, a difference of two
        values of similar size that bf16 hidden features would blur; the generator calls it on a few hundred
        rows per stage, so fp32 costs nothing measurable.
        """
        return estimate_value(self.policy, self.q, self.log_alpha, s0, skills, n_samples, "fp32")

    def snapshot(self) -> SACSnapshot:
        return SACSnapshot(self.policy, self.q, self.log_alpha, self.cfg.precision)

    def state_dict(self) -> dict[str, Any]:
        return {
            "policy": self.policy.state_dict(),
            "q": self.q.state_dict(),
            "q_target": self.q_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "opt_q": self.opt_q.state_dict(),
            "opt_pi": self.opt_pi.state_dict(),
            "opt_alpha": self.opt_alpha.state_dict(),
        }

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        expected = {"policy", "q", "q_target", "log_alpha", "opt_q", "opt_pi", "opt_alpha"}
        if set(d) != expected:
            raise ValueError(f"SAC state keys {sorted(d)} do not match {sorted(expected)}")
        self.policy.load_state_dict(d["policy"])
        self.q.load_state_dict(d["q"])
        self.q_target.load_state_dict(d["q_target"])
        with torch.no_grad():
            self.log_alpha.copy_(torch.as_tensor(d["log_alpha"]))
        self.opt_q.load_state_dict(d["opt_q"])
        self.opt_pi.load_state_dict(d["opt_pi"])
        self.opt_alpha.load_state_dict(d["opt_alpha"])
