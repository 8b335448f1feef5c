"""RSD's population P_z as arrays, and skills drawn from its mixture: what evaluation, pictures and
``rsd.load(...).sample_skills`` read of a skill generator (continuous or discrete)."""

from __future__ import annotations

from typing import Any

import numpy as np


def population_of(generator: Any, skill_dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids, means, stds, weights) of RSD's population P_z (empty arrays before the first stage)."""
    members = generator.population_members()
    if not members:
        return np.zeros(0, np.int64), np.zeros((0, skill_dim)), np.zeros((0, skill_dim)), np.zeros(0)
    ids = np.array([m[0] for m in members], np.int64)
    means = np.stack([m[2] for m in members]).astype(np.float64)
    stds = np.stack([m[3] for m in members]).astype(np.float64)
    weights = np.asarray(generator.population_weights(), np.float64)
    if len(weights) != len(ids) or not np.isfinite(weights).all() or weights.sum() <= 0:
        weights = np.full(len(ids), 1.0 / len(ids))  # before the first draw: no weights yet
    return ids, means, stds, weights


def sample_population(means: np.ndarray, stds: np.ndarray, weights: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n skills from the mixture Σ w_m N(mean_m, std_m²), clamped to [-1, 1] as the authors' sampler does."""
    rng = np.random.default_rng(seed)
    member = rng.choice(len(weights), size=n, p=weights / weights.sum())
    z = means[member] + stds[member] * rng.standard_normal((n, means.shape[1]))
    return np.clip(z, -1.0, 1.0).astype(np.float32)
