"""Zero-shot goal reaching (paper Table 1: FD / AR), docs/reference.md §8.2 and §15.9–15.12.

For every goal g of the env's fixed list (one per free cell, `rsd.envs.maze.zero_shot_goals`) one episode of T
steps runs from a fresh reset s_0. The goal state s_g is s_0 with its xy replaced by g. The skill given to the
policy depends on the method ("variant"):

    rsd       z = ψ(φ(s_g)) = tanh(2φ(s_g)/T), fixed                           (authors' code)
    metra-f   z = normalize(φ(s_g) − φ(s_0)), fixed                            (authors' code)
    metra-d   z_t = normalize(φ(s_g) − φ(s_t)), recomputed every step          (authors' helper)
    lsd-f/-d  as metra-f/-d with LSD's φ                                       (our choice, docs/reference.md §15.12)
    diayn     z = the mean of q(z | s_g)                                       (our choice, docs/reference.md §15.12)
    dads      z = the candidate, out of 1,000 from N(0, I), whose predicted mean xy step μ_xy(s_0, z) has
              the largest cosine with the goal direction g − xy(s_0)           (our choice, docs/reference.md §15.12)

Success rules: "early-stop" (default; the authors' iod code) — success as soon as ‖xy_t − g‖ < threshold and the
episode stops there, FD = the distance at that step or after step T; "final-distance" (the authors' tests code)
— no early stop, FD = the final distance, success iff FD < threshold. The threshold is 1.0 for the ant mazes and
0.25 maze2d units for pointmaze (both in the env's native units). Actions are stochastic by default (fidelity,
docs/reference.md §15.11).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from rsd.envs import ENV_NAMES, env_spec
from rsd.evaluation.cover import Rollouts, pad_rows, rollout
from rsd.storage.results import GOAL_PROTOCOLS, SUCCESS_RULES
from rsd.envs.collect import Collector

#: Zero-shot variants of each method (the first is the one a summary reports).
VARIANTS: dict[str, tuple[str, ...]] = {
    "rsd": ("rsd",),
    "metra": ("metra-d", "metra-f"),
    "lsd": ("lsd-d", "lsd-f"),
    "diayn": ("diayn",),
    "dads": ("dads",),
}
assert sorted(v for vs in VARIANTS.values() for v in vs) == sorted(GOAL_PROTOCOLS)
DADS_CANDIDATES = 1000
_EPS = 1e-8


@dataclass(frozen=True)
class GoalList:
    """An env's zero-shot goals: where each lies (``xy`` [G, 2], the coordinates ``info["xy"]`` reports), the
    distance within which it counts as reached, and the goal states [G, obs] of a registered env (None on the
    mazes, where s_g is s_0 with its xy replaced)."""

    xy: NDArray[np.float64]
    threshold: float
    states: NDArray[np.float32] | None = None


def goal_list(env: str, seed: int = 0) -> GoalList | None:
    """The zero-shot goals of ``env`` from its registration (``goals(seed)``: a maze's fixed list,
    ``rsd.envs.maze.zero_shot_goals``, or a registered env's), with its success threshold; None for an env
    without goals."""
    spec = env_spec(env)
    if spec.goals is None:
        return None
    states, xy = spec.goal_list(seed)
    return GoalList(xy, spec.threshold, states)


def has_goals(env: str) -> bool:
    """Whether zero-shot goal reaching is defined on ``env`` (without sampling its goals)."""
    return env_spec(env).goals is not None


def variants_for(method: str) -> tuple[str, ...]:
    if method not in VARIANTS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(VARIANTS)}")
    return VARIANTS[method]


def _normalize(x: torch.Tensor) -> torch.Tensor:
    return x / torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min(_EPS)


def goal_states(s0: torch.Tensor, goals: torch.Tensor, states: torch.Tensor | None = None) -> torch.Tensor:
    """s_g: the goal states ``states`` where given (a registered env's), else s_0 with its first two coordinates
    (the D4RL xy) replaced by the goal."""
    if states is not None:
        return states.to(s0.dtype)
    s_g = s0.clone()
    s_g[:, :2] = goals.to(s0.dtype)
    return s_g


def goal_skills(method: Any, variant: str, obs: torch.Tensor, goals: torch.Tensor,
                rng: np.random.Generator, states: torch.Tensor | None = None) -> torch.Tensor:
    """The skill of ``variant`` (the table above) that steers from ``obs`` [B, obs] towards ``goals`` [B, 2]; the
    goal states are ``states`` [B, obs] where given (a registered env's), else s_0 with its xy replaced."""
    s_g = goal_states(obs, goals, states)
    if variant in ("rsd", "diayn"):
        return method.represent(s_g).float()  # RSD: ψ(φ(s_g)); DIAYN: the mean of q(z | s_g)
    if variant in ("metra-f", "lsd-f", "metra-d", "lsd-d"):
        return _normalize(method.represent(s_g).float() - method.represent(obs).float())
    if variant == "dads":
        b, d = obs.shape[0], method.skill_dim
        cand = torch.as_tensor(rng.standard_normal((DADS_CANDIDATES, d)).astype(np.float32), device=obs.device)
        rows = obs.repeat_interleave(DADS_CANDIDATES, dim=0)
        step = method.skill_dynamics_mean(rows, cand.repeat(b, 1)).float()
        if states is None:  # the mazes: the predicted xy step against the goal's direction
            step, direction = step[:, :2].view(b, DADS_CANDIDATES, 2), _normalize(goals.to(obs.dtype) - obs[:, :2])
        else:  # a registered env: the predicted step of the whole state against s_g - s_0
            step, direction = step.view(b, DADS_CANDIDATES, -1), _normalize(s_g.float() - obs.float())
        cosine = (_normalize(step) * direction[:, None, :]).sum(-1)
        return cand[cosine.argmax(dim=1)]
    raise ValueError(f"unknown zero-shot variant {variant!r}")


class GoalPolicy:
    """A `rsd.envs.collect.Policy` that chooses the skill of each env's goal from its first observation (s_0).

    The collector's own skills are ignored. ``dynamic`` variants recompute the skill every step.
    """

    def __init__(self, agent: Any, method: Any, variant: str, goals: np.ndarray, seed: int = 0,
                 states: np.ndarray | None = None) -> None:
        self.agent, self.method, self.variant = agent, method, variant
        self.dynamic = variant.endswith("-d")
        self.rng = np.random.default_rng(seed)
        self.reset(goals, states)

    def reset(self, goals: np.ndarray, states: np.ndarray | None = None) -> None:
        """New goals (xy [B, 2]) and, for a registered env, their states [B, obs]."""
        device = self.method.device
        self.goals = torch.as_tensor(np.asarray(goals, np.float32), device=device)
        self.states = None if states is None else torch.as_tensor(np.asarray(states, np.float32), device=device)
        self.skills: torch.Tensor | None = None
        self.phi_goal: torch.Tensor | None = None

    def _first_skills(self, s0: torch.Tensor) -> torch.Tensor:
        if self.variant in ("metra-f", "lsd-f", "metra-d", "lsd-d"):
            self.phi_goal = self.method.represent(goal_states(s0, self.goals, self.states)).float()
        return goal_skills(self.method, self.variant, s0, self.goals, self.rng, self.states)

    def __call__(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor:
        if self.skills is None:
            self.skills = self._first_skills(obs)
        elif self.dynamic:
            assert self.phi_goal is not None
            self.skills = _normalize(self.phi_goal - self.method.represent(obs).float())
        return self.agent.act(obs, self.skills, deterministic)


@dataclass(frozen=True)
class GoalResult:
    variant: str
    success_rule: str
    threshold: float
    goals: NDArray[np.float64]  # [G, 2]
    final_distance: NDArray[np.float64]  # [G]
    success: NDArray[np.bool_]  # [G]
    arrival_step: NDArray[np.int64]  # [G], -1 where never within the threshold
    final_xy: NDArray[np.float64]  # [G, 2], where the episode ended under the rule
    rollouts: Rollouts = field(repr=False)

    @property
    def fd(self) -> float:
        return float(self.final_distance.mean())

    @property
    def ar(self) -> float:
        return float(self.success.mean())


def score(xy: np.ndarray, goals: np.ndarray, threshold: float, rule: str) -> tuple[np.ndarray, ...]:
    """(final_distance, success, arrival_step, final_xy) of trajectories ``xy`` [G, T+1, 2] towards ``goals``.

    Arrival is checked after every step (t ≥ 1), as the authors' loop checks the observation each step returns.
    """
    if rule not in SUCCESS_RULES:
        raise ValueError(f"unknown success rule {rule!r}; valid: {', '.join(SUCCESS_RULES)}")
    dist = np.linalg.norm(xy[:, 1:] - goals[:, None, :], axis=-1)  # [G, T]
    within = dist < threshold
    arrived = within.any(axis=1)
    first = np.where(arrived, within.argmax(axis=1), -1)
    g = np.arange(len(goals))
    if rule == "early-stop":
        stop = np.where(arrived, first, dist.shape[1] - 1)
        final_distance, success = dist[g, stop], arrived
    else:
        stop = np.full(len(goals), dist.shape[1] - 1)
        final_distance = dist[:, -1]
        success = final_distance < threshold
    return final_distance, success, np.where(arrived, first + 1, -1), xy[g, stop + 1]


def reach_goals(collector: Collector, agent: Any, method: Any, env: str, variant: str, *,
                success_rule: str = "early-stop", deterministic: bool = False, goal_seed: int = 0,
                seed: int = 0, goals: np.ndarray | None = None) -> GoalResult:
    """Run one episode per goal of ``env``'s list (:func:`goal_list`; or the maze goals ``goals``) with the skill of
    ``variant``."""
    if success_rule not in SUCCESS_RULES:
        raise ValueError(f"unknown success rule {success_rule!r}; valid: {', '.join(SUCCESS_RULES)}")
    listed = goal_list(env, goal_seed)
    if listed is None:
        with_goals = [name for name in ENV_NAMES if has_goals(name)]
        raise ValueError(f"zero-shot goals are defined for the mazes ({', '.join(with_goals)}) and for envs "
                         f"registered with goals=..., not {env!r}")
    if goals is not None:
        if listed.states is not None:
            raise ValueError(f"env {env!r}: its goals come from its registration; goals= is for the mazes")
        listed = GoalList(np.asarray(goals, np.float64), listed.threshold)
    goal_xy, states = listed.xy, listed.states
    b = collector.num_envs
    policy = GoalPolicy(agent, method, variant, goal_xy[:b], seed=seed)
    parts = []
    for start in range(0, len(goal_xy), b):
        chunk = goal_xy[start : start + b]
        take = len(chunk)
        policy.reset(pad_rows(chunk, b), None if states is None else pad_rows(states[start : start + b], b))
        # The collector's skills are ignored by GoalPolicy; zeros of the right shape satisfy its checks.
        dummy = np.zeros((b, method.skill_dim), np.float32)
        r = rollout(collector, policy, dummy, deterministic=deterministic)
        assert policy.skills is not None
        first = policy.skills.detach().float().cpu().numpy()
        parts.append(Rollouts(skills=first[:take], obs=r.obs[:take], xy=r.xy[:take]))
    rollouts = Rollouts(skills=np.concatenate([p.skills for p in parts]), obs=np.concatenate([p.obs for p in parts]),
                        xy=np.concatenate([p.xy for p in parts]))
    threshold = listed.threshold
    fd, success, arrival, final_xy = score(rollouts.xy, goal_xy, threshold, success_rule)
    return GoalResult(variant=variant, success_rule=success_rule, threshold=threshold, goals=goal_xy,
                      final_distance=fd, success=success, arrival_step=arrival, final_xy=final_xy,
                      rollouts=rollouts)
