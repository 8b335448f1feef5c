"""The collector's fast paths step MuJoCo directly; they must reproduce gymnasium stepping bit for bit."""

import numpy as np
import pytest
import torch

from rsd.envs import ENV_NAMES, make_env
from rsd.training.collect import Collector

STEPS = 60
NUM_ENVS = 3


class ClosedLoopPolicy:
    """Deterministic, obs-dependent actions, so a physics difference would change later actions too."""

    def __init__(self, obs_dim, skill_dim, action_dim):
        g = torch.Generator().manual_seed(0)
        self.w = torch.randn(obs_dim + skill_dim, action_dim, generator=g, dtype=torch.float32)

    def __call__(self, obs, skills, deterministic):
        return torch.tanh(torch.cat([obs, skills], dim=1) @ self.w)


def reference(name, seeds, policy, skills):
    """One env at a time through gymnasium's env.step, with the same policy."""
    obs_all, xy_all = [], []
    for seed, z in zip(seeds, skills):
        env = make_env(name, seed=seed, max_episode_steps=STEPS)
        obs, info = env.reset()
        trace, xys = [obs], [info["xy"]]
        for _ in range(STEPS):
            with torch.inference_mode():
                a = policy(torch.from_numpy(obs)[None], torch.from_numpy(z)[None], True)[0].numpy()
            obs, _, _, _, info = env.step(a)
            trace.append(obs)
            xys.append(info["xy"])
        obs_all.append(np.stack(trace))
        xy_all.append(np.stack(xys))
    return np.stack(obs_all), np.stack(xy_all)


BATCHABLE = [n for n in ENV_NAMES if n != "kitchen"]


@pytest.mark.parametrize("name", BATCHABLE)
def test_fast_paths_match_gymnasium_stepping(name):
    collectors = {
        "batch×1": Collector.make(name, NUM_ENVS, seed=3, max_episode_steps=STEPS, backend="batch", threads=1),
        "batch×2": Collector.make(name, NUM_ENVS, seed=3, max_episode_steps=STEPS, backend="batch", threads=2),
        "loop": Collector.make(name, NUM_ENVS, seed=3, max_episode_steps=STEPS, backend="loop"),
        "gym": Collector.make(name, NUM_ENVS, seed=3, max_episode_steps=STEPS, backend="gym"),
    }
    first = collectors["gym"]
    policy = ClosedLoopPolicy(first.obs_dim, 2, first.action_dim)
    skills = np.array([[0.5, -0.5], [-1.0, 0.2], [0.9, 0.9]], dtype=np.float32)
    seeds = [env.unwrapped.np_random_seed for env in first.envs]
    ref_obs, ref_xy = reference(name, seeds, policy, skills)
    for label, collector in collectors.items():
        paths = collector.collect(policy, skills, deterministic=True)
        np.testing.assert_array_equal(paths.obs, ref_obs[:, :-1], err_msg=label)
        np.testing.assert_array_equal(paths.next_obs, ref_obs[:, 1:], err_msg=label)
        np.testing.assert_array_equal(paths.xy, ref_xy, err_msg=label)
        collector.close()


@pytest.mark.parametrize("backend", ["batch", "loop"])
def test_envs_hold_the_final_state_after_a_fast_collect(backend):
    collector = Collector.make("antmaze-medium", 2, seed=0, max_episode_steps=20, backend=backend)
    policy = ClosedLoopPolicy(collector.obs_dim, 1, collector.action_dim)
    paths = collector.collect(policy, np.zeros((2, 1)), deterministic=True)
    for b, env in enumerate(collector.envs):
        raw = env.unwrapped
        np.testing.assert_array_equal(raw.observe(raw.data.qpos, raw.data.qvel), paths.final_obs[b])


@pytest.mark.parametrize("backend", ["batch", "loop"])
def test_the_kitchen_refuses_a_fast_path_and_auto_steps_it_through_gymnasium(backend):
    from rsd.training.collect import Collector

    envs = [make_env("kitchen", seed=s, max_episode_steps=5) for s in range(2)]
    with pytest.raises(ValueError, match="stepped through Gymnasium only"):
        Collector(envs, backend=backend)
    assert Collector(envs).backend == "gym"
