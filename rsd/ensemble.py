"""N networks of one shape as one: stacked weights, every layer one batched product over the seed axis.

The building block of training several seeds in one process: a step of N seeds' MLPs costs one
``torch.baddbmm`` per layer instead of N ``addmm`` calls, which amortises the per-kernel overhead that
dominates a 2×256 network's step on a CPU (and the launch overhead on a GPU). ``EnsembleMLP.from_mlps``
stacks existing :class:`rsd.nets.MLP` networks (so each seed keeps the initial weights its own stream
gave it) and ``member`` copies one back out; ``tests/test_ensemble.py`` checks that outputs and gradients
equal the separate networks'. ``benches/python/bench_ensemble.py`` measures the speed.

:mod:`rsd.training.vectorised` (seeds trained together, `rsd train --seeds`) stacks its seeds' networks with it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from rsd.nets import MLP, SpectralLinear, spectral_sigma


class EnsembleLinear(nn.Module):
    """``n`` linear layers ``in_features → out_features``: input ``[n, B, in]`` → output ``[n, B, out]``."""

    def __init__(self, n: int, in_features: int, out_features: int) -> None:
        super().__init__()
        if n < 1 or in_features < 1 or out_features < 1:
            raise ValueError(f"n, in_features and out_features must be >= 1; got {n}, {in_features}, {out_features}")
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(n, 1, out_features))
        for i in range(n):  # each member initialised as nn.Linear initialises one
            layer = nn.Linear(in_features, out_features)
            with torch.no_grad():
                self.weight[i].copy_(layer.weight.T)
                self.bias[i, 0].copy_(layer.bias)

    @property
    def n(self) -> int:
        return int(self.weight.shape[0])

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 3 or x.shape[0] != self.n:
            raise ValueError(f"input must have shape [n={self.n}, batch, features]; got {tuple(x.shape)}")
        return torch.baddbmm(self.bias, x, self.effective_weight())

    def effective_weight(self) -> Tensor:
        """The ``[n, in, out]`` weight the product uses (a subclass may normalise it)."""
        return self.weight

    @classmethod
    def from_linears(cls, layers: Sequence[nn.Linear]) -> EnsembleLinear:
        """The layers stacked (copies: the ensemble trains its own weights)."""
        first = layers[0]
        out = cls(len(layers), first.in_features, first.out_features)
        with torch.no_grad():
            out.weight.copy_(torch.stack([layer.weight.T for layer in layers]))
            out.bias.copy_(torch.stack([layer.bias[None] for layer in layers]))
        return out


class EnsembleSpectralLinear(EnsembleLinear):
    """``n`` :class:`rsd.nets.SpectralLinear` layers (LSD's φ): each member's weight divided by its own spectral
    norm estimate, the power iteration run on the members' ``u`` ``[n, out]`` and ``v`` ``[n, in]`` together by
    the rule the single layer uses (:func:`rsd.nets.spectral_sigma`)."""

    _u: Tensor
    _v: Tensor

    def __init__(self, n: int, in_features: int, out_features: int, power_iterations: int = 1,
                 eps: float = 1e-12) -> None:
        super().__init__(n, in_features, out_features)
        self.power_iterations, self.eps = power_iterations, eps
        self.register_buffer("_u", torch.nn.functional.normalize(torch.randn(n, out_features), dim=-1, eps=eps))
        self.register_buffer("_v", torch.nn.functional.normalize(torch.randn(n, in_features), dim=-1, eps=eps))

    def effective_weight(self) -> Tensor:
        # weight is [n, in, out]: member i's nn.Linear weight [out, in] is weight[i].T
        sigma = spectral_sigma(self.weight.mT, self._u, self._v, self.power_iterations, self.eps,
                               update=self.training)
        return self.weight / sigma

    @classmethod
    def from_linears(cls, layers: Sequence[nn.Linear]) -> EnsembleLinear:
        """The spectral-norm layers stacked, their power-iteration vectors and settings with them (copies)."""
        spectral = [layer for layer in layers if isinstance(layer, SpectralLinear)]
        if len(spectral) != len(layers):
            raise ValueError("EnsembleSpectralLinear stacks SpectralLinear layers only")
        out = super().from_linears(layers)
        assert isinstance(out, EnsembleSpectralLinear)
        with torch.no_grad():
            out._u.copy_(torch.stack([layer._u for layer in spectral]))
            out._v.copy_(torch.stack([layer._v for layer in spectral]))
        out.power_iterations, out.eps = spectral[0].power_iterations, spectral[0].eps
        return out


class EnsembleMLP(nn.Module):
    """``n`` MLPs of one shape (hidden layers with ``activation``, a linear output), every layer spectrally
    normalised with ``spectral_norm`` (as :class:`rsd.nets.MLP`'s)."""

    def __init__(self, n: int, sizes: Sequence[int], activation: Callable[[Tensor], Tensor] = torch.relu,
                 spectral_norm: bool = False) -> None:
        super().__init__()
        if len(sizes) < 2:
            raise ValueError(f"sizes must list at least the input and output widths; got {list(sizes)}")
        layer = EnsembleSpectralLinear if spectral_norm else EnsembleLinear
        self.layers = nn.ModuleList(layer(n, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.activation = activation
        self.spectral_norm = spectral_norm

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.layers[:-1]:
            x = self.activation(layer(x))
        return self.layers[-1](x)

    @classmethod
    def from_mlps(cls, mlps: Sequence[MLP]) -> EnsembleMLP:
        """Stack :class:`rsd.nets.MLP` networks of one shape (all with spectral norm, or none)."""
        first = mlps[0]
        if any(m.spectral_norm != first.spectral_norm for m in mlps):
            raise ValueError("MLPs with and without spectral norm cannot be stacked together")
        sizes = [first.hidden[0].in_features, *(h.out_features for h in first.hidden), first.output.out_features]
        out = cls(len(mlps), sizes, first.activation, first.spectral_norm)
        layer = EnsembleSpectralLinear if first.spectral_norm else EnsembleLinear
        for k in range(len(sizes) - 1):
            layers = [(list(m.hidden) + [m.output])[k] for m in mlps]
            out.layers[k] = layer.from_linears(layers)
        return out

    def member_weights(self, i: int) -> list[tuple[Tensor, Tensor]]:
        """Member ``i``'s (weight [out, in], bias [out]) per layer, as nn.Linear stores them (copies)."""
        return [(layer.weight[i].T.detach().clone(), layer.bias[i, 0].detach().clone()) for layer in self.layers]
