"""A minibatch of transitions as torch tensors on the training device."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from rsd._core import TransitionBuffer

#: The batch's keys, as the core defines them (the dicts TransitionBuffer.sample returns).
FIELDS: tuple[str, ...] = TransitionBuffer.FIELDS


@dataclass(frozen=True)
class Batch:
    """Transitions ``(s, s′, a, z, s_0, done)``: ``obs``/``next_obs``/``s0`` ``[n, obs_dim]``, ``actions``
    ``[n, action_dim]``, ``skills`` ``[n, skill_dim]``, ``dones`` ``[n]`` (1.0 on the last step of every path:
    the time limit is treated as terminal, docs/reference.md §3), all float32 on one device."""

    obs: Tensor
    next_obs: Tensor
    actions: Tensor
    skills: Tensor
    s0: Tensor
    dones: Tensor

    @property
    def size(self) -> int:
        return int(self.obs.shape[0])

    @staticmethod
    def from_numpy(d: Mapping[str, np.ndarray], device: torch.device | str, *, staged: bool | None = None) -> Batch:
        """Build from ``TransitionBuffer.sample`` output (keys ``obs, next_obs, actions, skills, s0, dones``).

        On a CUDA device (``staged`` None or True) the float arrays are packed into one pinned host buffer and
        moved in one asynchronous copy, instead of six copies from pageable memory, each of which waits for
        the host; ``staged=False`` takes the six plain copies (``benches/gpu_check.py`` times both)."""
        missing = [k for k in FIELDS if k not in d]
        if missing:
            raise KeyError(f"batch dict lacks {missing}; expected keys {list(FIELDS)}")
        device = torch.device(device)
        arrays = {k: np.asarray(d[k]) for k in FIELDS}
        if staged is None:
            staged = device.type == "cuda"
        if staged:
            tensors = stage(arrays, device, pin=device.type == "cuda")
        else:
            tensors = {k: _plain_copy(a, device) for k, a in arrays.items()}
        tensors["dones"] = tensors["dones"].reshape(-1)
        return Batch(**tensors)

    def to(self, device: torch.device | str) -> Batch:
        return Batch(**{k: getattr(self, k).to(device) for k in FIELDS})


def _plain_copy(a: np.ndarray, device: torch.device) -> Tensor:
    if a.dtype == np.uint8:  # pixels: moved as bytes, a quarter of the transfer, and made float there
        return torch.as_tensor(a).to(device, non_blocking=True).to(torch.float32)
    return torch.as_tensor(np.asarray(a, dtype=np.float32)).to(device, non_blocking=True)


def stage(arrays: Mapping[str, np.ndarray], device: torch.device, *, pin: bool) -> dict[str, Tensor]:
    """``arrays`` on ``device`` through one host buffer (pinned with ``pin``): the float arrays packed into it
    as float32 and moved in one copy, then viewed in their shapes; uint8 arrays (pixels) each moved as bytes
    (pinned too) and made float32 there. The values are those of the plain copies, bit for bit.

    A pinned buffer comes from torch's caching host allocator, which does not hand it out again before the
    asynchronous copy that reads it has finished, so a later step cannot overwrite a minibatch in flight."""
    out: dict[str, Tensor] = {}
    floats = {k: a for k, a in arrays.items() if a.dtype != np.uint8}
    total = sum(int(a.size) for a in floats.values())
    if floats:
        buffer = torch.empty(total, dtype=torch.float32, pin_memory=pin)
        host = buffer.numpy()
        offset = 0
        for a in floats.values():
            host[offset : offset + a.size] = a.reshape(-1)  # cast to float32 as it is copied
            offset += a.size
        moved = buffer.to(device, non_blocking=True)
        for (k, a), part in zip(floats.items(), moved.split([int(a.size) for a in floats.values()]), strict=True):
            out[k] = part.view(a.shape)
    for k, a in arrays.items():
        if a.dtype == np.uint8:
            t = torch.as_tensor(a)
            out[k] = (t.pin_memory() if pin else t).to(device, non_blocking=True).to(torch.float32)
    return {k: out[k] for k in arrays}
