"""Evaluation: CoverCoords (SPEC §8.1) as the authors' code computes it.

The full evaluation suite (the METRA protocol, zero-shot goals, pictures) is issue 5; the training
loop needs CoverCoords for its periodic evaluation rows and the final summary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rsd._core import CoverageGrid
from rsd.collect import Collector, Policy


@dataclass(frozen=True)
class CoverResult:
    protocol: str
    cover_coords: int
    num_trajectories: int


def cover_coords(collector: Collector, policy: Policy, skill_dim: int, *, num_trajectories: int = 100,
                 seed: int = 0, protocol: str = "authors") -> CoverResult:
    """Distinct unit cells of the D4RL xy over `num_trajectories` fresh rollouts.

    `authors` protocol: skills ~ U[-1, 1]^d i.i.d., stochastic actions, the initial state left out
    (SPEC §8.1). The skills come from their own generator seeded by `seed`, so evaluating never
    disturbs the training streams. `num_trajectories` is rounded up to whole collector batches.
    """
    if protocol != "authors":
        raise ValueError(f"unknown CoverCoords protocol {protocol!r}; this build has 'authors'")
    rng = np.random.default_rng(seed)
    grid = CoverageGrid(1.0)
    done = 0
    while done < num_trajectories:
        skills = rng.uniform(-1.0, 1.0, size=(collector.num_envs, skill_dim)).astype(np.float32)
        paths = collector.collect(policy, skills, deterministic=False)
        take = min(collector.num_envs, num_trajectories - done)
        grid.add(paths.xy[:take, 1:].reshape(-1, 2))
        done += take
    return CoverResult(protocol=protocol, cover_coords=grid.count(), num_trajectories=done)
