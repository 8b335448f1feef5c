"""Optimisation plumbing shared by the SAC learner and every method: Adam as the authors configure it, one
gradient step with optional global-norm clipping, learnable log-scalars (α, λ) and the single device→host
transfer that turns a step's losses into metrics."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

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


_deferred = threading.local()


@contextmanager
def deferred_metrics() -> Iterator[None]:
    """Inside the block, :func:`finalize_metrics` hands its metrics back as 0-d tensors on their device, without a
    host transfer and unchecked: the training loop sums them over an epoch's gradient steps and calls
    :func:`metrics_to_host` once, so a GPU is not synchronised at every step."""
    before = getattr(_deferred, "on", False)
    _deferred.on = True
    try:
        yield
    finally:
        _deferred.on = before


def named_metrics(losses: Mapping[str, Tensor], extras: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """The metrics of an update as a run logs them: ``loss_<name>`` for each loss, then the extras' own names."""
    return {f"loss_{k}": v for k, v in losses.items()} | dict(extras)


def finalize_metrics(losses: Mapping[str, Tensor], extras: Mapping[str, Tensor]) -> dict[str, Any]:
    """One device→host transfer for all metrics; raise ``FloatingPointError`` naming the first bad loss.

    Keys: ``loss_<name>`` for each loss, the extras' own names. Losses are checked in insertion order.
    Inside :func:`deferred_metrics` the values stay 0-d device tensors and the check waits for
    :func:`metrics_to_host`.
    """
    metrics = {k: t.detach().reshape(()).float() for k, t in named_metrics(losses, extras).items()}
    if getattr(_deferred, "on", False):
        return metrics
    return metrics_to_host(metrics)


def metrics_to_host(metrics: Mapping[str, Any]) -> dict[str, float]:
    """``metrics`` (tensors or numbers; e.g. sums over an epoch's steps) as floats, in one device→host transfer;
    ``FloatingPointError`` naming the first non-finite ``loss_<name>``, in insertion order."""
    names = list(metrics)
    tensors = [v if isinstance(v, Tensor) else None for v in metrics.values()]
    # float64 holds every float32 value exactly, and the float64 sums of an epoch as Python floats would be.
    present = [t.detach().reshape(()).double() for t in tensors if t is not None]
    moved = iter(torch.stack([t.to(present[0].device) for t in present]).tolist() if present else [])
    values = [next(moved) if t is not None else float(v) for t, v in zip(tensors, metrics.values(), strict=True)]
    for name, value in zip(names, values, strict=True):
        if name.startswith("loss_") and not math.isfinite(value):
            raise FloatingPointError(f"non-finite {name[len('loss_'):]} loss")
    return dict(zip(names, values, strict=True))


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
