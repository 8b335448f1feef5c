"""rsd: Regret-aware Skill Discovery (ICML 2025) and its baselines, with a Rust core.

The compiled core lives in :mod:`rsd._core` (replay buffer, seen-state KD-tree, skill population,
coverage grid); environments, networks, training and analysis are Python.
"""

import os as _os
from typing import TYPE_CHECKING as _TYPE_CHECKING

# Offscreen rendering (render_mode="rgb_array", `rsd video`) on a machine without a display: MuJoCo's EGL
# backend (Debian: libegl1 + libgl1-mesa-dri, which `make setup` installs where missing). MuJoCo reads
# MUJOCO_GL when it is first imported, so this must run before it; a user's own MUJOCO_GL (osmesa, glfw) wins.
if "MUJOCO_GL" not in _os.environ and not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY")):
    _os.environ["MUJOCO_GL"] = "egl"

from rsd._core import CoverageGrid, Population, SeenBuffer, TransitionBuffer  # noqa: E402
from rsd._gym_ids import register_gym_ids as _register_gym_ids  # noqa: E402
from rsd._version import __version__  # noqa: E402

# gymnasium.make("rsd/PointMazeLarge-v0") and the other built-in ids work after `import rsd`. This imports
# Gymnasium (not MuJoCo: the entry points are strings, resolved when an env is first made).
_register_gym_ids()

from rsd.training.callbacks import Callback, EpochEnd, StopAtReward  # noqa: E402  (no torch: a light module)

__all__ = ["Callback", "CoverageGrid", "EpochEnd", "Population", "SeenBuffer", "StopAtReward", "TransitionBuffer",
           "__version__", "load", "train"]


if _TYPE_CHECKING:
    from pathlib import Path as _Path

    from collections.abc import Sequence as _Sequence

    from rsd.agent import Agent as _Agent
    from rsd.config import TrainConfig as _TrainConfig
    from rsd.training.callbacks import CallbackLike as _CallbackLike


def train(config: "_TrainConfig", resume_dir: "str | _os.PathLike[str] | None" = None, *,
          callbacks: "_Sequence[_CallbackLike] | None" = None) -> "_Path":
    """Train `config` (an `rsd.config.TrainConfig`, e.g. from `rsd.config.make_config`) and return
    the run folder; with `resume_dir`, continue that run from its newest valid checkpoint.

    ``callbacks``: `rsd.Callback` objects or functions of an `rsd.EpochEnd`, called after every epoch; one that
    returns False stops the run after that epoch, checkpointed (`rsd.training.callbacks`). The CLI's `rsd train`
    is a thin layer over this. Imported lazily so that `import rsd` stays light.
    """
    from rsd.training.trainer import train as _train

    return _train(config, None if resume_dir is None else _os.fspath(resume_dir), callbacks=callbacks)


def load(run_dir: "str | _os.PathLike[str]", checkpoint: "str | int" = "latest",
         device: "str | None" = None) -> "_Agent":
    """The trained agent of a run folder (`rsd.agent.Agent`: ``act``, ``represent``, ``sample_skills``,
    ``goal_skill``, ``config``) at ``checkpoint`` ("latest" or an epoch number), on ``device`` (default: the
    run's). Imported lazily so that `import rsd` stays light."""
    from rsd.agent import load as _load

    return _load(run_dir, checkpoint, device)
