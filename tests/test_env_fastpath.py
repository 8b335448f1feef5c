"""The collector's fast paths step MuJoCo directly; they must reproduce gymnasium stepping bit for bit."""

import numpy as np
import pytest
import torch

from rsd.envs import ENV_NAMES, make_env
from rsd.envs.collect import Collector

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
    """Each env stepped through gymnasium's env.step, with the same policy.

    The envs advance in lockstep so that the policy sees the same [B, ·] batch as in the collector: a matrix
    product of one row and one of three rows may round differently (it did under torch 2.16 on an AVX2 CPU), and
    this test is about the physics, not the policy's kernels.
    """
    envs = [make_env(name, seed=seed, max_episode_steps=STEPS) for seed in seeds]
    first = [env.reset() for env in envs]
    obs = np.stack([o for o, _ in first])
    traces, xys = [obs], [np.stack([info["xy"] for _, info in first])]
    for _ in range(STEPS):
        with torch.inference_mode():
            actions = policy(torch.from_numpy(obs), torch.from_numpy(skills), True).numpy()
        steps = [env.step(a) for env, a in zip(envs, actions)]
        obs = np.stack([o for o, *_ in steps])
        traces.append(obs)
        xys.append(np.stack([step[-1]["xy"] for step in steps]))
    return np.stack(traces, axis=1), np.stack(xys, axis=1)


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
    from rsd.envs.collect import Collector

    envs = [make_env("kitchen", seed=s, max_episode_steps=5) for s in range(2)]
    with pytest.raises(ValueError, match="stepped through Gymnasium only"):
        Collector(envs, backend=backend)
    assert Collector(envs).backend == "gym"
