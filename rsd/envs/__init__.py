"""The paper's environments in the D4RL frame, on Gymnasium-Robotics (docs/reference.md §1, §12).

=================  =========================  ====  ====  ===========================================
name               Gymnasium id               obs   act   what
=================  =========================  ====  ====  ===========================================
pointmaze-large    rsd/PointMazeLarge-v0      4     2     D4RL maze2d-large-v1
antmaze-medium     rsd/AntMazeMedium-v0       29    8     D4RL antmaze-medium-diverse-v0 (D4RL ant)
antmaze-large      rsd/AntMazeLarge-v0        29    8     D4RL antmaze-large-diverse-v0 (D4RL ant)
ant                rsd/Ant-v0                 29    8     open-floor Ant of LSD / METRA
kitchen            rsd/Kitchen-v0             39    7     D4RL's Franka kitchen, METRA's end-effector control
                                                    (9 with joint velocities); pixels: 64·64·9 uint8
=================  =========================  ====  ====  ===========================================

Every env is a continuing task (reward 0, never terminates), truncated after ``max_episode_steps``
(300 by default), seeded by its own generator, and reports ``info["xy"]`` in the D4RL frame. ``import rsd``
registers the Gymnasium ids, so ``gymnasium.make("rsd/AntMazeLarge-v0")`` works too.

Any other Gymnasium env with ``Box`` spaces trains too: :func:`register` it (or name it ``module:callable``);
:mod:`rsd.envs.registry` says what it needs.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

from rsd._gym_ids import BUILTIN_ENVS, DEFAULT_MAX_EPISODE_STEPS, KITCHEN_TASKS, register_gym_ids
from rsd.envs._base import D4RLFrameEnv
from rsd.envs.registry import (
    EnvError,
    EnvSpec,
    builtin_names,
    import_modules,
    lookup,
    make_user_env,
    register,
    register_builtin,
    user_env_dims,
)
from rsd.envs.maze import (
    MazeGeometry,
    antmaze_to_pointmaze,
    draw,
    maze_geometry,
    pointmaze_to_antmaze,
    zero_shot_goals,
)


def _maze_goals(name: str, seed: int) -> tuple[None, NDArray[np.float64]]:
    """A maze's zero-shot goals (:func:`zero_shot_goals`); each goal state is the start state with its xy
    replaced by the goal (docs/reference.md §8.2)."""
    return None, zero_shot_goals(name, seed)


#: What is special about each built-in env, registered below: (observation size, action size), known without
#: building the env so that a configuration's memory can be checked before anything is written (the kitchen's
#: with joint-velocity control; :func:`action_size` knows both controls; tests/test_env_api.py checks them); the
#: mazes' zero-shot goals and success thresholds in native units (docs/reference.md §8.2); the kitchen's tasks.
_BUILTIN_TRAITS: dict[str, dict[str, Any]] = {
    "pointmaze-large": {"dims": (4, 2), "goal_threshold": 0.25},
    "antmaze-medium": {"dims": (29, 8), "goal_threshold": 1.0},
    "antmaze-large": {"dims": (29, 8), "goal_threshold": 1.0},
    "ant": {"dims": (29, 8)},
    "kitchen": {"dims": (39, 9), "tasks": KITCHEN_TASKS},
}
assert tuple(_BUILTIN_TRAITS) == tuple(BUILTIN_ENVS)
for _name, (_gid, _entry, _kwargs) in BUILTIN_ENVS.items():
    _traits = dict(_BUILTIN_TRAITS[_name])
    if "goal_threshold" in _traits:
        _traits["goals"] = functools.partial(_maze_goals, _name)
    register_builtin(_name, _gid, **_traits)

#: The built-in envs' names (each registered through :func:`rsd.envs.registry.register_builtin`).
ENV_NAMES: tuple[str, ...] = builtin_names()

#: name → (observation size, action size) of the built-in envs, as the table above.
ENV_DIMS: dict[str, tuple[int, int]] = {name: _BUILTIN_TRAITS[name]["dims"] for name in ENV_NAMES}


#: The envs that also render pixel observations (``obs_type="pixels"``).
PIXEL_ENVS: tuple[str, ...] = ("kitchen",)
OBS_TYPES: tuple[str, ...] = ("state", "pixels")  # rsd.config.OBS_TYPES, without importing the config


def observation_size(name: str, obs_type: str = "state", frame_stack: int = 3) -> int:
    """Values in one observation of env ``name`` with ``obs_type`` (the first number of :data:`ENV_DIMS` for
    state observations; 64·64·3·``frame_stack`` for the kitchen's pixels), known without building the env (a
    registered env is built once to read its space)."""
    spec = user_spec(name)
    if spec is not None:
        if obs_type != "state":
            raise ValueError(f"obs_type={obs_type!r} is available on {', '.join(PIXEL_ENVS)} only, not on {name!r}")
        return user_env_dims(spec)[0]
    check_name(name)
    if obs_type == "state":
        return ENV_DIMS[name][0]
    if obs_type != "pixels":
        raise ValueError(f"obs_type must be one of {', '.join(OBS_TYPES)}; got {obs_type!r}")
    if name not in PIXEL_ENVS:
        raise ValueError(f"obs_type=pixels is available on {', '.join(PIXEL_ENVS)} only, not on {name!r}")
    from rsd.envs.kitchen import obs_size

    return obs_size("pixels", frame_stack)


def action_size(name: str, kitchen_control: str = "") -> int:
    """Actions of env ``name``: the second number of :data:`ENV_DIMS`, or 7 for the kitchen with end-effector
    control (``kitchen_control`` empty means end-effector there, as :func:`make_env`)."""
    spec = user_spec(name)
    if spec is not None:
        return user_env_dims(spec)[1]
    check_name(name)
    if name != "kitchen":
        return ENV_DIMS[name][1]
    from rsd.envs.kitchen import ACTION_DIMS, check_control

    return ACTION_DIMS[check_control(kitchen_control or "end_effector")]


def gym_id(name: str) -> str:
    """The Gymnasium id of env ``name`` (e.g. ``antmaze-large`` → ``rsd/AntMazeLarge-v0``)."""
    return BUILTIN_ENVS[check_name(name)][0]


def check_name(name: str) -> str:
    """``name`` if it is one of :data:`ENV_NAMES`, else ValueError listing them."""
    if name not in ENV_NAMES:
        raise ValueError(f"unknown env {name!r}; valid names are: {', '.join(ENV_NAMES)}; or a name given to "
                         "rsd.envs.register, or a module:callable spec")
    return name


def env_spec(name: str) -> EnvSpec:
    """The registration of env ``name``, built in or not (what its evaluation scores: its goals, its tasks);
    ValueError for an unknown name, EnvError when a spec cannot be imported."""
    spec = lookup(name)
    if spec is None:
        check_name(name)  # raises, listing the names
        raise AssertionError(name)
    return spec


def user_spec(name: str) -> EnvSpec | None:
    """The registration of env ``name`` when it is not built in (registered, or a ``module:callable`` spec,
    imported now); None for a built-in env. EnvError when a spec cannot be imported."""
    return None if name in ENV_NAMES else lookup(name)


def cell_size(name: str) -> float:
    """The side of a CoverCoords cell on env ``name``: 1 (a unit of the floor) for the built-in envs."""
    spec = user_spec(name)
    return 1.0 if spec is None else spec.cell_size


def register_envs() -> None:
    """Register the built-in envs' Gymnasium ids (idempotent; ``import rsd`` does it)."""
    register_gym_ids()


def make_env(name: str, seed: int | None = None, max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
             render_mode: str | None = None, obs_type: str = "state", frame_stack: int = 3,
             kitchen_control: str = "", **render_size: int) -> gymnasium.Env[Any, Any]:
    """Build env ``name`` (one of :data:`ENV_NAMES`), truncated after ``max_episode_steps`` steps.

    ``seed`` seeds the env's reset noise; later ``reset()`` calls continue that stream. The result is the
    usual ``gymnasium.make`` stack; ``env.unwrapped`` is the :class:`D4RLFrameEnv`. ``render_mode`` is
    ``"rgb_array"`` (frames from ``env.render()``; ``width=`` / ``height=`` in pixels, default 480) or
    ``"human"`` (a window; needs a display). ``obs_type="pixels"`` (the kitchen only) gives METRA's stacked
    64×64 frames (``frame_stack`` of them) as observations instead of the state. ``kitchen_control`` (the kitchen
    only) is ``end_effector`` (METRA's, the default there) or ``joint_velocity``.
    """
    spec = user_spec(name)
    if spec is not None:
        if obs_type != "state" or kitchen_control or render_size or render_mode is not None:
            raise ValueError(f"env {name!r} is a registered env: obs_type, kitchen_control, render_mode and the "
                             "render size apply to the built-in envs only")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
        return make_user_env(spec, seed, max_episode_steps)
    gid = gym_id(name)
    observation_size(name, obs_type, frame_stack)  # a clear error for an unknown type or an env without pixels
    env_kwargs: dict[str, Any] = {}
    if obs_type != "state":
        from rsd.envs.kitchen import check_obs_type

        check_obs_type(obs_type, frame_stack)
        env_kwargs = {"obs_type": obs_type, "frame_stack": frame_stack}
    if name == "kitchen":
        from rsd.envs.kitchen import check_control

        env_kwargs["control"] = check_control(kitchen_control or "end_effector")
    elif kitchen_control:
        raise ValueError(f"kitchen_control applies to the kitchen only, not to {name!r}")
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
    unknown = set(render_size) - {"width", "height"}
    if unknown:
        raise TypeError(f"make_env got unexpected keyword arguments {sorted(unknown)}")
    return gymnasium.make(gid, max_episode_steps=max_episode_steps, seed=seed, render_mode=render_mode,
                          **render_size, **env_kwargs)



__all__ = [
    "DEFAULT_MAX_EPISODE_STEPS",
    "ENV_DIMS",
    "ENV_NAMES",
    "OBS_TYPES",
    "PIXEL_ENVS",
    "D4RLFrameEnv",
    "EnvError",
    "EnvSpec",
    "action_size",
    "cell_size",
    "env_spec",
    "import_modules",
    "register",
    "user_spec",
    "MazeGeometry",
    "antmaze_to_pointmaze",
    "check_name",
    "draw",
    "gym_id",
    "make_env",
    "maze_geometry",
    "observation_size",
    "pointmaze_to_antmaze",
    "register_envs",
    "zero_shot_goals",
]
