"""Zero-shot goal reaching (docs/reference.md §8.2, §15.10–15.12): the goal state, each variant's skill, both success rules."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rsd.envs.maze import zero_shot_goals
from rsd.envs import ENV_NAMES, env_spec
from rsd.evaluation.zeroshot import (
    VARIANTS,
    GoalPolicy,
    goal_list,
    goal_states,
    has_goals,
    reach_goals,
    score,
)
from rsd.envs.collect import Collector


class XYMethod:
    """φ(s) = xy(s): the ideal representation for goal reaching; ψ = tanh(φ) for the rsd variant."""

    skill_dim = 2
    device = torch.device("cpu")

    def represent(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[:, :2].clone()

    def skill_dynamics_mean(self, obs: torch.Tensor, skills: torch.Tensor) -> torch.Tensor:
        # DADS stand-in: the predicted state change moves xy along the skill.
        out = torch.zeros_like(obs)
        out[:, :2] = skills
        return out


class TowardsSkill:
    """Pushes the point mass along its skill (a unit direction for the -d variants), braking with velocity."""

    def act(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor:
        return torch.clamp(3.0 * skills - 1.0 * obs[:, 2:4], -1.0, 1.0)


def test_goal_state_replaces_only_xy():
    s0 = torch.arange(8.0).view(2, 4)
    s_g = goal_states(s0, torch.tensor([[9.0, 8.0], [7.0, 6.0]]))
    assert s_g.tolist() == [[9.0, 8.0, 2.0, 3.0], [7.0, 6.0, 6.0, 7.0]]
    assert s0[0, 0] == 0.0  # s_0 itself is untouched


def test_every_method_has_variants():
    assert VARIANTS["rsd"] == ("rsd",) and set(VARIANTS["metra"]) == {"metra-d", "metra-f"}
    assert set(VARIANTS["lsd"]) == {"lsd-d", "lsd-f"} and VARIANTS["diayn"] == ("diayn",)


def test_the_mazes_goals_and_thresholds_come_from_their_registration():
    """The thresholds of docs/reference.md §8.2, and the maze goal lists, are the built-in registrations'."""
    thresholds = {name: goal_list(name).threshold for name in ENV_NAMES if has_goals(name)}  # type: ignore[union-attr]
    assert thresholds == {"pointmaze-large": 0.25, "antmaze-medium": 1.0, "antmaze-large": 1.0}
    for name in thresholds:
        listed = goal_list(name, seed=3)
        assert listed is not None and listed.states is None  # s_g: the start state with its xy replaced
        np.testing.assert_array_equal(listed.xy, zero_shot_goals(name, 3))
    assert goal_list("ant") is None and goal_list("kitchen") is None
    assert env_spec("kitchen").tasks and not env_spec("pointmaze-large").tasks


def test_score_early_stop_vs_final_distance():
    goals = np.array([[0.0, 0.0], [0.0, 0.0]])
    # Trajectory 0 passes within 0.25 at step 2, then leaves; trajectory 1 never arrives.
    xy = np.array([
        [[2.0, 0.0], [1.0, 0.0], [0.1, 0.0], [1.0, 0.0]],
        [[2.0, 0.0], [1.5, 0.0], [1.0, 0.0], [0.5, 0.0]],
    ])
    fd, ok, arrival, final = score(xy, goals, 0.25, "early-stop")
    np.testing.assert_allclose(fd, [0.1, 0.5])
    assert ok.tolist() == [True, False] and arrival.tolist() == [2, -1]
    np.testing.assert_allclose(final, [[0.1, 0.0], [0.5, 0.0]])
    fd, ok, arrival, final = score(xy, goals, 0.25, "final-distance")
    np.testing.assert_allclose(fd, [1.0, 0.5])
    assert ok.tolist() == [False, False] and arrival.tolist() == [2, -1]
    with pytest.raises(ValueError, match="early-stop, final-distance"):
        score(xy, goals, 0.25, "closest")


def test_initial_state_does_not_count_as_arrival():
    xy = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    _, ok, arrival, _ = score(xy, np.zeros((1, 2)), 0.25, "early-stop")
    assert not ok[0] and arrival[0] == -1


@pytest.fixture(scope="module")
def collector():
    with Collector.make("pointmaze-large", 4, seed=0, max_episode_steps=150) as c:
        yield c


def near_goals() -> np.ndarray:
    """Goals of the fixed list in the start cell's row that a straight push can reach (open corridor)."""
    goals = zero_shot_goals("pointmaze-large")
    return goals[:4]


@pytest.mark.parametrize("variant", ["metra-d", "lsd-d"])
def test_dynamic_variant_with_ideal_phi_reaches_nearby_goals(collector, variant):
    goals = near_goals()
    result = reach_goals(collector, TowardsSkill(), XYMethod(), "pointmaze-large", variant, goals=goals)
    start = result.rollouts.xy[:, 0]
    assert (result.final_distance < np.linalg.norm(goals - start, axis=1)).all()
    assert result.ar >= 0.5
    assert ((result.arrival_step > 0) == result.success).all()


def test_fixed_variant_keeps_the_first_skill(collector):
    goals = near_goals()
    policy = GoalPolicy(TowardsSkill(), XYMethod(), "metra-f", goals)
    obs = torch.tensor([[1.0, 1.0, 0.0, 0.0]] * 4)
    policy(obs, torch.zeros(4, 2), False)
    z0 = policy.skills.clone()
    policy(obs + 0.5, torch.zeros(4, 2), False)
    torch.testing.assert_close(policy.skills, z0)
    expected = torch.as_tensor(goals, dtype=torch.float32) - 1.0
    torch.testing.assert_close(z0, expected / expected.norm(dim=1, keepdim=True))


def test_rsd_and_diayn_skills_are_the_representation_of_the_goal_state():
    goals = np.array([[0.3, -0.2]])
    obs = torch.tensor([[1.0, 1.0, 0.5, 0.5]])
    for variant in ("rsd", "diayn"):
        policy = GoalPolicy(TowardsSkill(), XYMethod(), variant, goals)
        policy(obs, torch.zeros(1, 2), False)
        torch.testing.assert_close(policy.skills, torch.tensor([[0.3, -0.2]]))


def test_dads_picks_the_candidate_pointing_at_the_goal():
    goals = np.array([[5.0, 1.0], [1.0, -5.0]])
    obs = torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]])
    policy = GoalPolicy(TowardsSkill(), XYMethod(), "dads", goals, seed=0)
    policy(obs, torch.zeros(2, 2), False)
    z = policy.skills
    direction = torch.tensor([[1.0, 0.0], [0.0, -1.0]])
    cosine = (z / z.norm(dim=1, keepdim=True) * direction).sum(1)
    assert (cosine > 0.99).all()


def test_open_arena_has_no_goals(collector):
    with pytest.raises(ValueError, match="mazes"):
        reach_goals(collector, TowardsSkill(), XYMethod(), "ant", "metra-d")
