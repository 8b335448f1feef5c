"""CoverCoords protocols (docs/reference.md §8.1, §15.13): skill counts and priors, action mode, per-trajectory cells."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rsd._core import CoverageGrid
from rsd.cli.smoke import UniformRandomPolicy
from rsd.evaluation.cover import PROTOCOLS, cover_coords, rollout, trajectory_cells
from rsd.envs.collect import Collector


class RecordingPolicy:
    """Random actions; remembers the skills and the action mode it was called with."""

    def __init__(self, action_dim: int) -> None:
        self.inner = UniformRandomPolicy(action_dim, seed=0)
        self.skills: list[np.ndarray] = []
        self.modes: set[bool] = set()

    def __call__(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor:
        if not self.skills or not np.array_equal(self.skills[-1], skills.numpy()):
            self.skills.append(skills.numpy().copy())
        self.modes.add(deterministic)
        return self.inner(obs, skills, deterministic)


@pytest.fixture(scope="module")
def collector():
    with Collector.make("pointmaze-large", 8, seed=0, max_episode_steps=20) as c:
        yield c


def unit_prior(n: int, rng: np.random.Generator) -> np.ndarray:
    g = rng.standard_normal((n, 2))
    return (g / np.linalg.norm(g, axis=1, keepdims=True)).astype(np.float32)


def test_protocol_table_matches_the_papers():
    assert (PROTOCOLS["authors"].num_trajectories, PROTOCOLS["authors"].deterministic) == (100, False)
    assert (PROTOCOLS["metra"].num_trajectories, PROTOCOLS["metra"].deterministic) == (48, True)


def test_authors_protocol_uniform_skills_stochastic_actions(collector):
    policy = RecordingPolicy(collector.action_dim)
    result = cover_coords(collector, policy, 2, protocol="authors", seed=1, num_trajectories=20)
    assert result.num_trajectories == 20 and result.rollouts.xy.shape == (20, 21, 2)
    assert policy.modes == {False}
    z = result.rollouts.skills
    assert z.min() >= -1 and z.max() <= 1 and not np.allclose(np.linalg.norm(z, axis=1), 1.0)


def test_metra_protocol_prior_skills_deterministic_actions(collector):
    policy = RecordingPolicy(collector.action_dim)
    result = cover_coords(collector, policy, 2, protocol="metra", prior=unit_prior, seed=1, num_trajectories=12)
    assert policy.modes == {True}
    np.testing.assert_allclose(np.linalg.norm(result.rollouts.skills, axis=1), 1.0, rtol=1e-5)
    # 12 trajectories in batches of 8: the padded second batch repeats its last skill, the padding is dropped.
    assert result.num_trajectories == 12 and len(policy.skills) == 2
    np.testing.assert_array_equal(policy.skills[1][4:], np.repeat(policy.skills[1][3:4], 4, axis=0))


def test_metra_protocol_needs_a_prior(collector):
    with pytest.raises(ValueError, match="prior"):
        cover_coords(collector, RecordingPolicy(2), 2, protocol="metra")


def test_unknown_protocol_is_refused(collector):
    with pytest.raises(ValueError, match="authors, metra"):
        cover_coords(collector, RecordingPolicy(2), 2, protocol="paper")


def test_same_seed_same_skills(collector):
    a = cover_coords(collector, RecordingPolicy(2), 2, seed=5, num_trajectories=8)
    b = cover_coords(collector, RecordingPolicy(2), 2, seed=5, num_trajectories=8)
    np.testing.assert_array_equal(a.rollouts.skills, b.rollouts.skills)


def test_union_of_trajectory_cells_is_cover_coords(collector):
    result = cover_coords(collector, RecordingPolicy(2), 2, seed=2, num_trajectories=16)
    union = np.unique(np.concatenate(result.cells), axis=0)
    assert len(union) == result.cover_coords
    grid = CoverageGrid(1.0)
    grid.add(np.ascontiguousarray(result.rollouts.xy[:, 1:].reshape(-1, 2)))
    assert grid.count() == result.cover_coords


def test_trajectory_cells_leave_out_the_initial_state():
    xy = np.array([[[0.5, 0.5], [1.5, 0.5], [1.7, 0.2], [2.1, -0.3]]])
    (cells,) = trajectory_cells(xy)
    assert cells.tolist() == [[1, 0], [2, -1]]


def test_rollout_keeps_the_last_observation(collector):
    r = rollout(collector, RecordingPolicy(2), np.zeros((3, 2), np.float32), deterministic=False)
    assert r.obs.shape == (3, 21, collector.obs_dim)
    np.testing.assert_allclose(r.obs[:, :, :2], r.xy, atol=1e-5)
