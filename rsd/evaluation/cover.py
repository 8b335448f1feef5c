"""CoverCoords (docs/reference.md §8.1) under the two protocols the papers use, and the rollouts behind it.

    authors  100 skills z ~ U[-1, 1]^d i.i.d., stochastic actions (the RSD repo, for every method)
    metra    48 skills from the method's own prior, deterministic actions (METRA's repo: unit vectors for
             METRA/LSD — and RSD, whose pre-generator prior is the same —, N(0, I) for DIAYN/DADS, docs/reference.md §15.13)

In both, each trajectory starts from a fresh reset and runs T steps; the metric is the number of distinct
unit floor-cells of the D4RL xy over all trajectories, the initial state left out. Zero-shot goal reaching
is in `rsd.evaluation.zeroshot`; loading a checkpoint and writing eval.parquet in `rsd.evaluation.run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rsd._core import CoverageGrid
from rsd.envs import cell_size
from rsd.storage.results import COVER_PROTOCOLS
from rsd.envs.collect import Collector, Policy

#: A skill prior: (number of skills, rng) → float32 array [n, d].
Prior = Callable[[int, np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class CoverProtocol:
    name: str
    num_trajectories: int
    deterministic: bool
    #: "uniform" = U[-1, 1]^d; "prior" = the method's native skill prior
    skills: str


PROTOCOLS = {
    "authors": CoverProtocol("authors", 100, deterministic=False, skills="uniform"),
    "metra": CoverProtocol("metra", 48, deterministic=True, skills="prior"),
}
assert tuple(PROTOCOLS) == COVER_PROTOCOLS


def check_protocol(name: str) -> CoverProtocol:
    if name not in PROTOCOLS:
        raise ValueError(f"unknown CoverCoords protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


@dataclass(frozen=True)
class Rollouts:
    """N trajectories of T steps: ``obs`` and ``xy`` include the initial state (index 0)."""

    skills: NDArray[np.float32]  # [N, d]
    obs: NDArray[np.float32]  # [N, T+1, obs_dim]
    xy: NDArray[np.float64]  # [N, T+1, 2], D4RL frame, native units

    @property
    def num(self) -> int:
        return int(self.skills.shape[0])


def pad_rows(rows: np.ndarray, n: int) -> np.ndarray:
    """``rows`` extended to ``n`` rows by repeating its last one (a collector batch has a fixed size)."""
    return rows if len(rows) >= n else np.concatenate([rows, np.repeat(rows[-1:], n - len(rows), axis=0)])


def rollout(collector: Collector, policy: Policy, skills: np.ndarray, *, deterministic: bool,
            after_batch: Callable[[int], None] | None = None) -> Rollouts:
    """Run one trajectory per row of ``skills`` in batches of ``collector.num_envs`` (the last batch is
    padded by repeating its final skill; the padding trajectories are dropped). ``after_batch(take)``, if
    given, runs after each batch, before the next one resets the envs; ``take`` is how many of the batch's
    trajectories are kept."""
    skills = np.asarray(skills, dtype=np.float32)
    if skills.ndim != 2 or skills.shape[0] == 0:
        raise ValueError(f"skills must have shape [N >= 1, d], got {skills.shape}")
    b = collector.num_envs
    obs, xy = [], []
    for start in range(0, len(skills), b):
        chunk = skills[start : start + b]
        take = len(chunk)
        paths = collector.collect(policy, pad_rows(chunk, b), deterministic=deterministic)
        obs.append(np.concatenate([paths.obs, paths.next_obs[:, -1:]], axis=1)[:take])
        xy.append(paths.xy[:take])
        if after_batch is not None:
            after_batch(take)
    return Rollouts(skills=skills, obs=np.concatenate(obs), xy=np.concatenate(xy))


def trajectory_cells(xy: np.ndarray, cell: float = 1.0) -> list[NDArray[np.int64]]:
    """The distinct floor cells ``[k, 2]`` (of side ``cell``) each trajectory visited after its initial state."""
    cells = np.floor(np.asarray(xy, dtype=np.float64)[:, 1:] / cell).astype(np.int64)
    return [np.unique(c, axis=0) for c in cells]


@dataclass(frozen=True)
class CoverResult:
    protocol: str
    cover_coords: int
    num_trajectories: int
    rollouts: Rollouts = field(repr=False)
    #: per trajectory, its distinct floor cells (eval.parquet stores them so analysis can re-aggregate)
    cells: list[NDArray[np.int64]] = field(repr=False)


def protocol_skills(protocol: CoverProtocol, skill_dim: int, rng: np.random.Generator,
                    prior: Prior | None, discrete: bool = False) -> NDArray[np.float32]:
    """The protocol's skills; with one-hot (``discrete``) skills both protocols draw from the method's prior
    (uniform one-hot), as a box of uniform vectors is not a skill then."""
    n = protocol.num_trajectories
    if protocol.skills == "uniform" and not discrete:
        return rng.uniform(-1.0, 1.0, size=(n, skill_dim)).astype(np.float32)
    if prior is None:
        raise ValueError(f"the {protocol.name!r} protocol draws skills from the method's prior; pass prior=")
    z = np.asarray(prior(n, rng), dtype=np.float32)
    if z.shape != (n, skill_dim):
        raise ValueError(f"prior returned skills of shape {z.shape}, expected {(n, skill_dim)}")
    return z


def cover_coords(collector: Collector, policy: Policy, skill_dim: int, *, protocol: str = "authors",
                 prior: Prior | None = None, seed: int = 0, num_trajectories: int | None = None,
                 discrete: bool = False) -> CoverResult:
    """CoverCoords of ``policy`` under ``protocol`` (see the module docstring).

    The skills come from their own generator seeded by ``seed``, so evaluating never disturbs the training
    streams. ``num_trajectories`` overrides the protocol's count (tests use fewer).
    """
    spec = check_protocol(protocol)
    if num_trajectories is not None:
        if num_trajectories < 1:
            raise ValueError(f"num_trajectories must be >= 1, got {num_trajectories}")
        spec = CoverProtocol(spec.name, int(num_trajectories), spec.deterministic, spec.skills)
    rng = np.random.default_rng(seed)
    skills = protocol_skills(spec, skill_dim, rng, prior, discrete)
    rollouts = rollout(collector, policy, skills, deterministic=spec.deterministic)
    cell = cell_size(collector.env_name)
    grid = CoverageGrid(cell)
    grid.add(np.ascontiguousarray(rollouts.xy[:, 1:].reshape(-1, 2)))
    return CoverResult(protocol=spec.name, cover_coords=grid.count(), num_trajectories=rollouts.num,
                       rollouts=rollouts, cells=trajectory_cells(rollouts.xy, cell))
