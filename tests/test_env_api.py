"""Every env is a valid Gymnasium env with the promised spaces, seeding, truncation and info."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rsd.envs import ENV_NAMES, D4RLFrameEnv, gym_id, make_env

SHAPES = {"pointmaze-large": (4, 2), "antmaze-medium": (29, 8), "antmaze-large": (29, 8), "ant": (29, 8),
          "kitchen": (39, 7)}  # the kitchen with its default end-effector control
DT = {"pointmaze-large": 0.01, "antmaze-medium": 0.1, "antmaze-large": 0.1, "ant": 0.05, "kitchen": 0.08}


def rollout(env, actions):
    obs, _ = env.reset()
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return np.stack(out)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_check_env_passes(name):
    env = make_env(name, seed=0)
    with warnings.catch_warnings():
        # Unbounded Box observation spaces are expected for MuJoCo states.
        warnings.filterwarnings("ignore", message=".*Box observation space m.*infinity")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("name", ENV_NAMES)
def test_spaces_and_step_outputs(name):
    obs_dim, action_dim = SHAPES[name]
    env = make_env(name, seed=0)
    assert isinstance(env.unwrapped, D4RLFrameEnv)
    assert env.observation_space.shape == (obs_dim,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (action_dim,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    assert env.unwrapped.dt == pytest.approx(DT[name])
    obs, info = env.reset()
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32
    assert info["xy"].shape == (2,)
    obs, reward, terminated, truncated, info = env.step(np.ones(action_dim, dtype=np.float32))
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32
    assert reward == 0.0 and terminated is False and truncated is False
    # The first two observation entries are the D4RL-frame position.
    np.testing.assert_allclose(obs[:2], info["xy"], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_gymnasium_registration(name):
    env = gymnasium.make(gym_id(name), seed=3)
    assert isinstance(env.unwrapped, D4RLFrameEnv)
    assert env.spec.max_episode_steps == 300
    env.close()


def test_import_rsd_alone_registers_the_ids_without_loading_mujoco():
    """In a fresh interpreter, `import rsd` is enough for gymnasium.make of a built-in id; MuJoCo loads only
    when the env is made."""
    import subprocess
    import sys

    code = ("import sys, rsd, gymnasium\n"
            "assert 'mujoco' not in sys.modules and 'rsd.envs' not in sys.modules, 'imported too early'\n"
            "print(sorted(i for i in gymnasium.registry if i.startswith('rsd/')))\n"
            "env = gymnasium.make('rsd/PointMazeLarge-v0')\n"
            "print(type(env.unwrapped).__name__, env.reset(seed=0)[0].shape)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    ids, made = done.stdout.strip().splitlines()
    assert ids == str(sorted(gym_id(n) for n in ENV_NAMES))
    assert made == "PointMazeEnv (4,)"


@pytest.mark.parametrize("name", ["pointmaze-large", "antmaze-large"])
def test_truncates_at_the_callers_limit_and_never_terminates(name):
    env = make_env(name, seed=0, max_episode_steps=25)
    env.reset()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    flags = [env.step(action)[2:4] for _ in range(25)]
    assert all(not terminated for terminated, _ in flags)
    assert [truncated for _, truncated in flags] == [False] * 24 + [True]


def test_default_episode_length_is_300():
    env = make_env("pointmaze-large", seed=0)
    env.reset()
    steps = 0
    while True:
        steps += 1
        if env.step(np.zeros(2, dtype=np.float32))[3]:
            break
    assert steps == 300


@pytest.mark.parametrize("name", ENV_NAMES)
def test_same_seed_same_trajectory(name):
    _, action_dim = SHAPES[name]
    actions = np.random.default_rng(7).uniform(-1, 1, size=(40, action_dim)).astype(np.float32)
    a = rollout(make_env(name, seed=11), actions)
    b = rollout(make_env(name, seed=11), actions)
    c = rollout(make_env(name, seed=12), actions)
    np.testing.assert_array_equal(a, b)
    if name == "kitchen":  # D4RL's kitchen starts from one fixed state: no reset noise to seed
        np.testing.assert_array_equal(a, c)
    else:
        assert not np.array_equal(a[0], c[0])


def test_reset_seed_overrides_and_resets_continue_the_stream():
    env = make_env("antmaze-medium", seed=1)
    first, _ = env.reset()
    second, _ = env.reset()
    assert not np.array_equal(first, second)
    again, _ = make_env("antmaze-medium", seed=99).reset(seed=1)
    np.testing.assert_array_equal(first, again)
