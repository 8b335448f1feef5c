"""Gaussian and tanh-Gaussian log-densities: the one place these formulas live.

The policy's tanh-Gaussian (:func:`tanh_normal_log_prob`, garage's formula with the Jacobian
``log(1 − a² + 1e-6)``), the generator's density of stored data (:func:`tanh_normal_log_prob_of_data`, which
clips the data to [−1, 1] first), DIAYN's diagonal Normal (log-std parametrised) and DADS's unit-variance
Normal. They differ in parametrisation (std or log-std) and in how they guard atanh, exactly as the code
each method follows does, so each keeps its own arithmetic (results are bit-identical to the authors' order
of operations).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

#: ½·log 2π.
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
#: garage TanhNormal.log_prob's epsilon (atanh and the Jacobian term).
TANH_EPS = 1e-6


def tanh_normal_log_prob(
    action: Tensor, mean: Tensor, log_std: Tensor, pre_tanh: Tensor | None = None
) -> Tensor:
    """log π(a) of a = tanh(u), u ~ N(mean, exp(log_std)), summed over the last axis.

    With ``pre_tanh`` given (a reparameterised sample) u is used as is; without it u is recovered from the
    action as ``½·log((1+ε+a)/(1+ε−a))`` (garage's TanhNormal, used by the authors' value estimate).
    The Jacobian term is ``log(1 − a² + 1e-6)``.
    """
    if pre_tanh is None:
        pre_tanh = 0.5 * torch.log((1.0 + TANH_EPS + action) / (1.0 + TANH_EPS - action))
    z = (pre_tanh - mean) * torch.exp(-log_std)
    return tanh_log_prob_from_standard(z, log_std, action)


def tanh_log_prob_from_standard(z: Tensor, log_std: Tensor, action: Tensor) -> Tensor:
    """log π(a) from the standardised pre-tanh value z = (u − mean)/std (a sample's noise), as above."""
    normal = -0.5 * z.square() - log_std - HALF_LOG_2PI
    return (normal - torch.log(1.0 - action.square() + TANH_EPS)).sum(dim=-1)


def normal_log_prob(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Diagonal Normal log-density summed over the last axis (broadcasting)."""
    return (-0.5 * ((x - mean) / std) ** 2 - torch.log(std) - HALF_LOG_2PI).sum(-1)


def tanh_inverse_and_log_jacobian(x: Tensor, eps: float = TANH_EPS) -> tuple[Tensor, Tensor]:
    """``(u, J)`` for garage's TanhNormal log-prob of data ``x [..., d]``: ``log q = log N(u) - J``.

    ``u = atanh(x)`` as garage computes it, ``0.5 log((1 + eps + x) / (1 + eps - x))``, and
    ``J = Σ log(clip(1 - x², 0, 1) + eps)``. ``x`` is clipped to [-1, 1] first so both stay finite
    (ψ = tanh(·) can round to ±1 in float32). Neither depends on the generator's parameters, so
    they can be computed once per stage for the stored final states.
    """
    x = x.clamp(-1.0, 1.0)
    u = 0.5 * torch.log((1.0 + eps + x) / (1.0 + eps - x))
    log_jacobian = torch.log((1.0 - x * x).clamp(0.0, 1.0) + eps).sum(-1)
    return u, log_jacobian


def tanh_normal_log_prob_of_data(x: Tensor, mu: Tensor, sigma: Tensor, eps: float = TANH_EPS) -> Tensor:
    """log TanhNormal(mu, sigma) at data ``x`` via atanh, docs/reference.md §2 policy row (garage formula)."""
    u, log_jacobian = tanh_inverse_and_log_jacobian(x, eps)
    return normal_log_prob(u, mu, sigma) - log_jacobian


def diagonal_normal_log_prob(x: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """log N(x; mean, diag exp(log_std)²) summed over the last axis (fp32)."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - HALF_LOG_2PI).sum(dim=-1)


def unit_normal_log_prob(x: Tensor, mean: Tensor) -> Tensor:
    """log N(x; mean, I) summed over the last axis."""
    return (-0.5 * (x - mean).square() - HALF_LOG_2PI).sum(dim=-1)
