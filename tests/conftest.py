"""Shared helpers for the test suite."""

import numpy as np
import pytest


def make_path(t: int, obs_dim: int, action_dim: int, skill_dim: int, tag: float, rng=None):
    """One path whose obs rows encode (tag, step) so that sampled rows can be traced back."""
    steps = np.arange(t, dtype=np.float32)
    obs = np.repeat((tag * 1000 + steps)[:, None], obs_dim, axis=1).astype(np.float32)
    obs += np.arange(obs_dim, dtype=np.float32) * 0.001
    next_obs = obs + 1.0
    actions = np.repeat(-(tag * 1000 + steps)[:, None], action_dim, axis=1).astype(np.float32)
    skill = np.full(skill_dim, tag, dtype=np.float32)
    dones = np.zeros(t, dtype=np.float32)
    dones[-1] = 1.0
    return obs, next_obs, actions, np.tile(skill, (t, 1)), dones


@pytest.fixture
def path_factory():
    return make_path
