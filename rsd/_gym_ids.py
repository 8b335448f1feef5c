"""The Gymnasium ids of the built-in envs, registered by ``import rsd``.

Kept apart from :mod:`rsd.envs` so that registering them imports Gymnasium only: the entry points are strings,
and MuJoCo, the models and Gymnasium-Robotics load when an env is first made.
"""

from __future__ import annotations

from typing import Any

#: Episode length of the built-in envs' Gymnasium registrations (the authors' T).
DEFAULT_MAX_EPISODE_STEPS = 300

#: name → (Gymnasium id, entry point, constructor kwargs)
BUILTIN_ENVS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "pointmaze-large": ("rsd/PointMazeLarge-v0", "rsd.envs.pointmaze:PointMazeEnv", {}),
    "antmaze-medium": ("rsd/AntMazeMedium-v0", "rsd.envs.antmaze:AntMazeEnv", {"maze": "medium"}),
    "antmaze-large": ("rsd/AntMazeLarge-v0", "rsd.envs.antmaze:AntMazeEnv", {"maze": "large"}),
    "ant": ("rsd/Ant-v0", "rsd.envs.ant:AntEnv", {}),
    "kitchen": ("rsd/Kitchen-v0", "rsd.envs.kitchen:KitchenEnv", {}),
}


#: The kitchen's seven tasks, in the order of the evaluation columns. The first six are METRA's kitchen score
#: (its ``envs/lexa/mykitchen.py``, ``calc_eval_metrics``: bottom burner, light switch, slide cabinet, hinge
#: cabinet, microwave, kettle); the top burner is Gymnasium-Robotics' seventh task. Here, with the table above,
#: so that the kitchen's registration and the results' schema read one list without importing MuJoCo.
KITCHEN_TASKS: tuple[str, ...] = (
    "bottom_burner", "light_switch", "slide_cabinet", "hinge_cabinet", "microwave", "kettle", "top_burner",
)


def register_gym_ids() -> None:
    """Register the built-in envs' Gymnasium ids (idempotent), so that ``gymnasium.make("rsd/Kitchen-v0")``
    works after ``import rsd``."""
    import gymnasium

    for gid, entry_point, kwargs in BUILTIN_ENVS.values():
        if gid not in gymnasium.registry:
            gymnasium.register(gid, entry_point=entry_point, kwargs=kwargs,
                               max_episode_steps=DEFAULT_MAX_EPISODE_STEPS)
