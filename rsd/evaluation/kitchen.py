"""Tasks completed on the kitchen (the paper's appendix experiment): how many of the kitchen's manipulation
tasks at least one evaluation trajectory completes, as METRA's kitchen scores its skills.

Skills: every one-hot skill once for discrete skills (METRA's kitchen evaluation rolls out each skill);
``CONTINUOUS_TRAJECTORIES`` skills from the method's prior otherwise. Deterministic actions, as METRA's
evaluation of option trajectories. A task counts when any step of any trajectory passes its test
(:func:`rsd.envs.kitchen.task_success`; each env records it in ``tasks_done`` from its state, so the score is
the same with state or pixel observations). ``tasks`` is METRA's score over its six tasks; ``tasks_all`` adds
the top burner, the seventh task Gymnasium-Robotics defines.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rsd.envs import env_spec
from rsd.envs.kitchen import METRA_TASKS, TASKS
from rsd.evaluation.cover import Rollouts, rollout
from rsd.envs.collect import Collector, Policy

#: Trajectories of a kitchen evaluation with continuous skills (METRA's num_random_trajectories).
CONTINUOUS_TRAJECTORIES = 48


@dataclass
class KitchenResult:
    rollouts: Rollouts
    #: bool [N, 7]: which of rsd.envs.kitchen.TASKS each trajectory completed at some step
    done: NDArray[np.bool_]
    #: the tasks the columns of ``done`` stand for (the env's registration; rsd.envs.kitchen.TASKS)
    tasks_named: tuple[str, ...] = TASKS

    @property
    def completed(self) -> NDArray[np.bool_]:
        """bool [7]: the tasks some trajectory completed."""
        return self.done.any(axis=0)

    @property
    def tasks(self) -> int:
        """METRA's score: completed tasks among its six."""
        return int(self.completed[: len(METRA_TASKS)].sum())

    @property
    def tasks_all(self) -> int:
        """Completed tasks among all seven."""
        return int(self.completed.sum())

    def metrics(self) -> dict[str, float]:
        row = {"eval_kitchen_tasks": float(self.tasks), "eval_kitchen_tasks_all": float(self.tasks_all)}
        row.update({f"eval_kitchen_{name}": float(done) for name, done in zip(TASKS, self.completed, strict=True)})
        return row


def evaluation_skills(skill_dim: int, discrete: bool, prior: Callable[[int, np.random.Generator], np.ndarray],
                      seed: int) -> NDArray[np.float32]:
    if discrete:
        return np.eye(skill_dim, dtype=np.float32)
    return np.asarray(prior(CONTINUOUS_TRAJECTORIES, np.random.default_rng(seed)), dtype=np.float32)


def kitchen_tasks(collector: Collector, policy: Policy, skills: NDArray[np.float32]) -> KitchenResult:
    """Roll out one trajectory per skill (deterministic actions) and test every step for every task.

    After each batch of :func:`rsd.evaluation.cover.rollout`, the envs' ``tasks_done`` (every state since the
    reset, tested) are read before the next batch resets them."""
    named = env_spec(collector.env_name).tasks
    if not named:
        raise ValueError(f"tasks completed are defined on envs registered with tasks (the kitchen), not on "
                         f"{collector.env_name!r}")
    done: list[NDArray[np.bool_]] = []

    def read_tasks(take: int) -> None:
        done.append(np.stack([env.unwrapped.tasks_done.copy() for env in collector.envs])[:take])

    rollouts = rollout(collector, policy, skills, deterministic=True, after_batch=read_tasks)
    return KitchenResult(rollouts=rollouts, done=np.concatenate(done), tasks_named=named)
