"""Rendering: every env draws RGB frames offscreen (MuJoCo EGL, no display, no GPU) and passes Gymnasium's
render checks; the frames show the agent where it is."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rsd.envs import ENV_NAMES, gym_id, make_env


@pytest.mark.parametrize("name", ENV_NAMES)
def test_rgb_array_frames_pass_gymnasium_checks(name):
    env = gymnasium.make(gym_id(name), render_mode="rgb_array", width=96, height=64)
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # a picture, not a blank
    env.close()


def test_the_frame_follows_the_agent():
    env = make_env("pointmaze-large", seed=0, render_mode="rgb_array", width=120, height=120)
    env.reset(seed=0)
    before = env.render()
    for _ in range(60):
        env.step(np.array([1.0, 0.0], np.float32))
    after = env.render()
    assert np.abs(before.astype(int) - after.astype(int)).sum() > 0
    env.close()


def test_bad_render_arguments_are_clear_errors(monkeypatch):
    with pytest.raises(ValueError, match="render_mode must be one of rgb_array, human"):
        make_env("pointmaze-large", render_mode="ascii")
    with pytest.raises(ValueError, match="width must be an int"):
        make_env("pointmaze-large", render_mode="rgb_array", width=5)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    from rsd.envs.pointmaze import PointMazeEnv

    # Without a display gymnasium.make would wrap "human" in its pygame window; the env itself says why not.
    env = PointMazeEnv(render_mode="human")
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.DependencyNotInstalled, match="needs a display"):
        env.render()
    env.close()


def test_render_without_a_mode_warns_and_returns_none():
    env = make_env("pointmaze-large")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None
    env.close()
