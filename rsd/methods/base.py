"""The method interface, and the skill priors the methods share (optimisation helpers: rsd.optim).

A method owns the representation φ (or DADS's skill dynamics), its optimisers and dual variable, the skill
prior and the intrinsic reward. The trainer calls, per gradient step::

    metrics = method.update_representation(batch)   # φ step then λ step (docs/reference.md §5, §9)
    rewards = method.rewards(batch)                 # with the updated φ (docs/reference.md §6.1)
    metrics |= sac.update(batch, rewards)           # Q → π → α → Polyak (docs/reference.md §6.2)

``cfg`` is any object with the ``TrainConfig`` attribute names whose "auto" values are resolved
(``rsd.config.resolve``, the one owner of those rules).
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from contextlib import AbstractContextManager
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from rsd.batch import Batch
from rsd.config import resolved
from rsd.nets import autocast, observation_front
from rsd.optim import finalize_metrics, gradient_step


def unit_vector_skills(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """``g / ‖g‖`` with ``g ~ N(0, I_d)`` (METRA/LSD prior; RSD before the buffer is ready), float32 [n, d]."""
    g = rng.standard_normal((n, dim))
    return (g / np.linalg.norm(g, axis=-1, keepdims=True)).astype(np.float32)


def one_hot_skills(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """One-hot skills with a uniformly drawn index (every method's discrete prior), float32 [n, d]."""
    return np.eye(dim, dtype=np.float32)[rng.integers(0, dim, size=n)]


def zero_centred(skills: Tensor) -> Tensor:
    """METRA's discrete skill vector ``(onehot − 1/d)·d/(d − 1)``: zero mean, 1 at the skill's index."""
    d = skills.shape[-1]
    return (skills - skills.mean(dim=-1, keepdim=True)) * (d / (d - 1))


def gaussian_skills(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """``z ~ N(0, I_d)`` (DIAYN/DADS prior), float32 [n, d]."""
    return rng.standard_normal((n, dim)).astype(np.float32)


class Method(abc.ABC):
    """One skill-discovery method (docs/reference.md §5, §9). Subclasses register their modules and optimisers."""

    name: str = ""

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, skill_dim: int, device: torch.device | str):
        self.cfg = cfg
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.skill_dim = skill_dim
        self.device = torch.device(device)
        self.grad_clip = float(resolved(cfg, "grad_clip_norm"))
        #: one-hot skills (cfg.skill_type "discrete")
        self.discrete = cfg.skill_type == "discrete"
        self.modules: dict[str, nn.Module] = {}
        self.optimizers: dict[str, torch.optim.Optimizer] = {}
        #: what φ's MLP sees per observation, and the pixel encoder in front of it (None: the state itself)
        self.obs_features, self.obs_front = observation_front(cfg.obs_type, obs_dim, cfg.frame_stack)

    #: Whether the method's φ goes through :meth:`rsd.nets.Encoder.mean_pair` (RSD, METRA; not LSD, whose
    #: spectral-norm layers take the plain forward), so that `bf16_paired_phi` applies to it.
    pairs_phi: bool = False

    def autocast(self) -> AbstractContextManager[object]:
        """bf16 autocast for the representation nets under precision bf16 with `bf16_representation`, or with
        `bf16_paired_phi` for a method whose φ runs paired (see both fields' docs); fp32 otherwise."""
        bf16 = self.cfg.precision == "bf16" and (
            getattr(self.cfg, "bf16_representation", False) or self.paired()
        )
        return autocast("bf16" if bf16 else "fp32", self.device)

    def paired(self) -> bool:
        """Whether φ(s′) is carried as φ(s) plus a difference under bf16 (`bf16_paired_phi`)."""
        return self.pairs_phi and bool(getattr(self.cfg, "bf16_paired_phi", False))

    @abc.abstractmethod
    def prior_skills(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """[n, d] float32 skills from the method's prior."""

    #: Whether :meth:`representation_step` and :meth:`rewards` are written for tensors with a leading seed axis
    #: (each loss a mean over the last axis; the dual's value broadcast as ``[n, 1]``), so that seeds trained
    #: together run them once on stacked networks (rsd.training.stacked.StackedMethod).
    stackable: bool = False

    def update_representation(self, batch: Batch) -> dict[str, float]:
        """One representation step (φ then λ; DADS: skill dynamics); metrics as Python floats. By default the
        step :meth:`representation_step` defines; a method may override this instead (it is then not stacked)."""
        return finalize_metrics(*self.representation_step(batch))

    def representation_step(self, batch: Batch) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """The representation step on ``batch``: its gradient steps (through :meth:`_gradient_step`), then its
        (losses, extras) as :func:`rsd.optim.finalize_metrics` takes them."""
        raise NotImplementedError(f"{type(self).__name__} defines neither representation_step nor "
                                  "update_representation")

    def standard_normal(self, shape: tuple[int, ...]) -> Tensor:
        """Standard-normal draws on the method's device from torch's stream (stacked seeds: each seed's row from its
        own stream), for a method whose reward or step is random (DADS's alternative skills)."""
        return torch.randn(shape, device=self.device)

    def _gradient_step(self, optimizer: torch.optim.Optimizer, loss: Tensor, params: list[Tensor]) -> None:
        """zero_grad → backward → clip at ``grad_clip`` → step (stacked seeds: per seed)."""
        gradient_step(optimizer, loss, params, self.grad_clip)

    @abc.abstractmethod
    def rewards(self, batch: Batch) -> Tensor:
        """[B] intrinsic rewards with the current (just updated) representation, no gradient."""

    @abc.abstractmethod
    def represent(self, obs: Tensor) -> Tensor:
        """[N, d] representation of observations (ψ(φ(s)) for RSD, φ(s) otherwise), no gradient."""

    def state_dict(self) -> dict[str, Any]:
        return {
            "method": self.name,
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
        }

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        if d.get("method") != self.name:
            raise ValueError(f"state is for method {d.get('method')!r}, not {self.name!r}")
        _check_keys("modules", d["modules"], self.modules)
        _check_keys("optimizers", d["optimizers"], self.optimizers)
        for k, m in self.modules.items():
            m.load_state_dict(d["modules"][k])
        for k, o in self.optimizers.items():
            o.load_state_dict(d["optimizers"][k])

    def _register(self, name: str, module: nn.Module) -> Any:
        module.to(self.device)
        self.modules[name] = module
        return module


def _check_keys(what: str, got: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    if set(got) != set(expected):
        raise ValueError(f"state {what} keys {sorted(got)} do not match {sorted(expected)}")
