"""rsd.envs.collect: lockstep collection into [B, T, ·] arrays ready for the replay buffer."""

import numpy as np
import pytest
import torch

from rsd._core import CoverageGrid, TransitionBuffer
from rsd.envs.collect import Collector, Paths

B, T, D = 4, 30, 3


class GaussianPolicy(torch.nn.Module):
    """A tiny tanh-Gaussian policy: the interface the trainer's policy will have."""

    def __init__(self, obs_dim, skill_dim, action_dim):
        super().__init__()
        torch.manual_seed(0)
        self.net = torch.nn.Linear(obs_dim + skill_dim, 2 * action_dim)
        self.calls = 0

    def forward(self, obs, skills, deterministic):
        self.calls += 1
        assert obs.dtype == torch.float32 and skills.dtype == torch.float32
        assert torch.is_inference_mode_enabled()
        mean, log_std = self.net(torch.cat([obs, skills], 1)).chunk(2, 1)
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * torch.randn_like(mean))


@pytest.fixture(scope="module", params=["pointmaze-large", "antmaze-large"])
def collector(request):
    c = Collector.make(request.param, B, seed=0, max_episode_steps=T)
    yield c
    c.close()


def skills():
    return np.linspace(-1, 1, B * D, dtype=np.float32).reshape(B, D)


def test_shapes_dtypes_and_dones(collector):
    policy = GaussianPolicy(collector.obs_dim, D, collector.action_dim)
    paths = collector.collect(policy, skills())
    o, a = collector.obs_dim, collector.action_dim
    assert isinstance(paths, Paths) and paths.num_paths == B and paths.length == T
    assert paths.obs.shape == paths.next_obs.shape == (B, T, o)
    assert paths.actions.shape == (B, T, a) and paths.skills.shape == (B, T, D)
    assert paths.dones.shape == (B, T) and paths.xy.shape == (B, T + 1, 2)
    for arr in (paths.obs, paths.next_obs, paths.actions, paths.skills, paths.dones):
        assert arr.dtype == np.float32
    assert paths.xy.dtype == np.float64
    np.testing.assert_array_equal(paths.dones[:, :-1], 0.0)
    np.testing.assert_array_equal(paths.dones[:, -1], 1.0)
    np.testing.assert_array_equal(paths.skills, np.repeat(skills()[:, None], T, axis=1))
    np.testing.assert_array_equal(paths.obs[:, 1:], paths.next_obs[:, :-1])
    np.testing.assert_allclose(paths.next_obs[:, :, :2], paths.xy[:, 1:], atol=1e-5)
    np.testing.assert_allclose(paths.obs[:, 0, :2], paths.xy[:, 0], atol=1e-5)
    assert policy.calls == T  # one batched call per step
    assert np.all(np.abs(paths.actions) <= 1.0)


def test_paths_go_into_the_transition_buffer(collector):
    paths = collector.collect(GaussianPolicy(collector.obs_dim, D, collector.action_dim), skills())
    buffer = TransitionBuffer(1000, collector.obs_dim, collector.action_dim, D, seed=0)
    buffer.add_paths(paths.obs, paths.next_obs, paths.actions, paths.skills, paths.dones)
    assert len(buffer) == B * T
    single = TransitionBuffer(1000, collector.obs_dim, collector.action_dim, D, seed=0)
    for b in range(B):
        single.add_path(paths.obs[b], paths.next_obs[b], paths.actions[b], paths.skills[b], paths.dones[b])
    assert len(single) == B * T


def test_xy_trace_feeds_coverage(collector):
    paths = collector.collect(GaussianPolicy(collector.obs_dim, D, collector.action_dim), skills())
    grid = CoverageGrid(bin_size=1.0)
    grid.add(paths.xy[:, 1:].reshape(-1, 2))
    assert 1 <= grid.count() <= B * T


def test_each_collect_resets_and_continues_the_seeded_streams():
    policy = None
    runs = []
    for _ in range(2):
        c = Collector.make("pointmaze-large", B, seed=5, max_episode_steps=T)
        policy = policy or GaussianPolicy(c.obs_dim, D, c.action_dim)
        runs.append([c.collect(policy, skills(), deterministic=True) for _ in range(2)])
    (a1, a2), (b1, b2) = runs
    np.testing.assert_array_equal(a1.obs, b1.obs)  # same seed, same paths
    np.testing.assert_array_equal(a2.obs, b2.obs)
    assert not np.array_equal(a1.obs[:, 0], a2.obs[:, 0])  # fresh reset each collect
    # Each env has its own stream.
    assert len({tuple(row) for row in a1.obs[:, 0]}) == B
    other = Collector.make("pointmaze-large", B, seed=6, max_episode_steps=T)
    assert not np.array_equal(other.collect(policy, skills(), deterministic=True).obs[:, 0], a1.obs[:, 0])


def test_deterministic_and_stochastic_actions():
    c = Collector.make("pointmaze-large", B, seed=0, max_episode_steps=T)
    policy = GaussianPolicy(c.obs_dim, D, c.action_dim)
    twin = Collector.make("pointmaze-large", B, seed=0, max_episode_steps=T)
    det = c.collect(policy, skills(), deterministic=True)
    det_twin = twin.collect(policy, skills(), deterministic=True)
    np.testing.assert_array_equal(det.actions, det_twin.actions)
    c2 = Collector.make("pointmaze-large", B, seed=0, max_episode_steps=T)
    sto = c2.collect(policy, skills(), deterministic=False)
    np.testing.assert_array_equal(sto.obs[:, 0], det.obs[:, 0])
    assert not np.allclose(sto.actions, det.actions)


def test_skills_as_a_tensor():
    c = Collector.make("pointmaze-large", B, seed=0, max_episode_steps=5)
    paths = c.collect(GaussianPolicy(c.obs_dim, D, c.action_dim), torch.from_numpy(skills()))
    np.testing.assert_array_equal(paths.skills[:, 0], skills())


def test_policy_threads_are_restored():
    before = torch.get_num_threads()
    c = Collector.make("pointmaze-large", 2, seed=0, max_episode_steps=3, policy_threads=1)
    c.collect(GaussianPolicy(c.obs_dim, 1, c.action_dim), np.zeros((2, 1)))
    assert torch.get_num_threads() == before


# ---- bad input ------------------------------------------------------------------------------------------


def small():
    return Collector.make("pointmaze-large", 2, seed=0, max_episode_steps=4)


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), np.zeros(2), np.zeros((2, 2, 1)), np.full((2, 2), np.nan)])
def test_bad_skills(bad):
    c = small()
    with pytest.raises(ValueError, match="skills"):
        c.collect(GaussianPolicy(c.obs_dim, 2, c.action_dim), bad)


def test_policy_output_of_the_wrong_shape():
    c = small()
    with pytest.raises(ValueError, match=r"shape \(2, 3\), expected \(2, 2\)"):
        c.collect(lambda obs, z, det: torch.zeros(2, 3), np.zeros((2, 1)))


def test_policy_output_with_nan():
    c = small()
    with pytest.raises(ValueError, match="non-finite"):
        c.collect(lambda obs, z, det: torch.full((2, 2), float("nan")), np.zeros((2, 1)))


def test_policy_output_not_a_tensor():
    c = small()
    with pytest.raises(TypeError, match="torch.Tensor"):
        c.collect(lambda obs, z, det: np.zeros((2, 2)), np.zeros((2, 1)))


def test_bad_collector_arguments():
    with pytest.raises(ValueError, match="unknown env"):
        Collector.make("maze", 2)
    with pytest.raises(ValueError, match="num_envs"):
        Collector.make("pointmaze-large", 0)
    with pytest.raises(ValueError, match="backend"):
        Collector.make("pointmaze-large", 2, backend="threads")
    with pytest.raises(ValueError, match="threads"):
        Collector.make("pointmaze-large", 2, threads=0)
    with pytest.raises(ValueError, match="same env"):
        from rsd.envs import make_env

        Collector([make_env("pointmaze-large"), make_env("antmaze-large")])
    with pytest.raises(ValueError, match="empty"):
        Collector([])


def test_auto_backend_uses_mujoco_batch_when_available():
    pytest.importorskip("mujoco.batch")
    assert small().backend == "batch"
