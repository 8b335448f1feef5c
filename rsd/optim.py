"""Optimisation plumbing shared by the SAC learner and every method: Adam as the authors configure it, one
gradient step with optional global-norm clipping, learnable log-scalars (α, λ) and the single device→host
transfer that turns a step's losses into metrics."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import torch
from torch import Tensor, nn


def gradient_step(
    optimizer: torch.optim.Optimizer, loss: Tensor, params: list[Tensor], clip: float
) -> None:
    """zero_grad → backward → (global-norm clip at ``clip`` if > 0) → step, without a host sync."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if clip > 0:
        torch.nn.utils.clip_grad_norm_(params, clip, foreach=True)
    optimizer.step()


def finalize_metrics(losses: Mapping[str, Tensor], extras: Mapping[str, Tensor]) -> dict[str, float]:
    """One device→host transfer for all metrics; raise ``FloatingPointError`` naming the first bad loss.

    Keys: ``loss_<name>`` for each loss, the extras' own names. Losses are checked in insertion order.
    """
    tensors = [t.detach().reshape(()).float() for t in (*losses.values(), *extras.values())]
    values = torch.stack(tensors).tolist()
    for name, value in zip(losses, values):
        if not math.isfinite(value):
            raise FloatingPointError(f"non-finite {name} loss")
    names = [f"loss_{k}" for k in losses] + list(extras)
    return dict(zip(names, values))


def adam(params: Iterable[Tensor], lr: float) -> torch.optim.Adam:
    """Adam with default betas/eps, as every optimiser of the authors (docs/reference.md §2).

    The fused kernel (same update rule) where the device has one: 3–8 % faster per gradient step on the CPU
    (measured at 2×256 and 2×1024), fewer kernel launches on CUDA.
    """
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except RuntimeError:  # a device without a fused Adam kernel
        return torch.optim.Adam(params, lr=lr)


class Scalar(nn.Module):
    """A learnable scalar stored as its logarithm (log λ, log α)."""

    def __init__(self, value: float):
        super().__init__()
        self.log = nn.Parameter(torch.tensor(math.log(value), dtype=torch.float32))

    def value(self) -> Tensor:
        return self.log.exp()
