"""`rsd smoke`: a short end-to-end check that the installation works (a few seconds).

Collects one epoch (16 × 300 steps) of uniform-random actions on pointmaze-large, stores it in the
Rust replay buffer, samples a minibatch, measures CoverCoords, and exercises the seen-state KD-tree
and the skill population on the visited positions.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from rsd._core import CoverageGrid, Population, SeenBuffer, TransitionBuffer
from rsd.envs.collect import Collector


class UniformRandomPolicy:
    """Actions ~ U[-1, 1]^A from a seeded torch generator (the CoverCoords floor of any method)."""

    def __init__(self, action_dim: int, seed: int) -> None:
        self.action_dim = action_dim
        self.gen = torch.Generator().manual_seed(seed)

    def __call__(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor:
        return torch.rand(obs.shape[0], self.action_dim, generator=self.gen) * 2 - 1


def run(seed: int = 0, env: str = "pointmaze-large") -> int:
    t0 = time.perf_counter()
    with Collector.make(env, num_envs=16, seed=seed) as collector:
        policy = UniformRandomPolicy(collector.action_dim, seed)
        skills = np.random.default_rng(seed).uniform(-1, 1, size=(16, 2)).astype(np.float32)
        t = time.perf_counter()
        paths = collector.collect(policy, skills)
        collect_s = time.perf_counter() - t
    buf = TransitionBuffer(100_000, paths.obs.shape[-1], paths.actions.shape[-1], 2, seed=seed)
    buf.add_paths(paths.obs, paths.next_obs, paths.actions, skills, paths.dones)
    batch = buf.sample(256)
    grid = CoverageGrid(1.0)
    grid.add(paths.xy[:, 1:].reshape(-1, 2))
    seen = SeenBuffer(2)
    seen.extend(paths.xy[:, -1])
    nearest_idx, _ = seen.nearest(np.zeros((1, 2)))
    pop = Population(2, 20)
    pop.add(np.zeros(2), np.full(2, 0.3))
    print(f"rsd smoke: {env}, 16 x {paths.length} random-action steps collected in {collect_s:.2f} s")
    print(f"  replay buffer: {len(buf):,} transitions; sampled a minibatch of {batch['obs'].shape[0]} "
          f"(obs dim {batch['obs'].shape[1]}, action dim {batch['actions'].shape[1]})")
    print(f"  CoverCoords of the random policy: {grid.count()} cells")
    print(f"  nearest final position to the origin: path {int(nearest_idx[0])}; "
          f"population entropy {pop.entropy(1000, seed):.3f}")
    print(f"ok in {time.perf_counter() - t0:.1f} s")
    return 0
