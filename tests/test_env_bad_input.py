"""Bad input gets a clear ValueError: unknown env names, malformed actions."""

import numpy as np
import pytest

from rsd.envs import ENV_NAMES, make_env, maze_geometry, zero_shot_goals


def test_unknown_env_name_lists_the_valid_names():
    with pytest.raises(ValueError) as err:
        make_env("antmaze-huge")
    message = str(err.value)
    assert "antmaze-huge" in message
    for name in ENV_NAMES:
        assert name in message


def test_maze_helpers_reject_non_mazes():
    with pytest.raises(ValueError, match="not a maze"):
        maze_geometry("ant")
    with pytest.raises(ValueError, match="not a maze"):
        zero_shot_goals("ant")


@pytest.mark.parametrize("steps", [0, -3, 2.5, True])
def test_bad_episode_length(steps):
    with pytest.raises(ValueError, match="max_episode_steps"):
        make_env("pointmaze-large", max_episode_steps=steps)


@pytest.fixture(scope="module", params=["pointmaze-large", "antmaze-large"])
def env(request):
    e = make_env(request.param, seed=0)
    e.reset()
    return e


@pytest.mark.parametrize("shape", [(), (1,), (3,), (2, 8), (9,)])
def test_wrong_action_shape(env, shape):
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(shape, dtype=np.float32))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action(env, bad):
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[0] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)


def test_non_numeric_action(env):
    with pytest.raises(ValueError, match="action"):
        env.step(["left"] * env.action_space.shape[0])


def test_bad_action_leaves_the_state_alone(env):
    before = env.unwrapped.data.qpos.copy()
    with pytest.raises(ValueError):
        env.step(np.full(env.action_space.shape, np.nan))
    np.testing.assert_array_equal(env.unwrapped.data.qpos, before)
