"""Where a run's skills come from each epoch: the method's prior, or RSD's regret-aware generator.

The training loop asks its source for the epoch's skills (:meth:`SkillSource.choose`) and, once the paths are
collected, tells it what they did (:meth:`SkillSource.observe`: the cells each path added, ψ of each path's last
state). What a source needs beyond that stays inside it: RSD's source owns the previous-stage snapshot of the agent
and computes the regret Reg(z) = V_current(z) − V_last(z) at the run's fixed start state (docs/reference.md §7.3,
§7.6); the trainer knows nothing of either.

Checkpoints hold a source's state under the keys runs have always used (``prior_rng``, ``last_agent``,
``generator``), so old run folders resume unchanged.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from torch import Tensor

from rsd.training.diagnostics import weight_evenness


class SkillSource:
    """The skills of every epoch from the method's prior (every method but RSD), drawn from the run's prior
    stream ``rng``."""

    #: RSD's skill generator (its population is evaluated and saved); None for a prior.
    generator: Any = None

    def __init__(self, method: Any, num_skills: int, rng: np.random.Generator) -> None:
        self.method = method
        self.num_skills = num_skills
        self.rng = rng

    def choose(self, buffer_ready: bool) -> tuple[np.ndarray, dict[str, float]]:
        """The epoch's skills [num_skills, d] (float32) and what the source logs about them."""
        return self.method.prior_skills(self.num_skills, self.rng), {}

    def observe(self, skills: np.ndarray, new_cells: np.ndarray, final_states: np.ndarray) -> dict[str, float]:
        """The epoch's paths were collected with ``skills``: the cells each one added to the run's coverage and
        ψ of each one's last state. Returns diagnostics for the epoch's row."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {"last_agent": None, "generator": None, "prior_rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["prior_rng"]


class RegretSkills(SkillSource):
    """RSD's skills: its generator chooses them, weighing each by its regret under the current agent against the
    snapshot taken when the previous stage ended (V_last ≡ 0 before the first). The prior stream is kept in the
    checkpoint, as for every run, though RSD does not draw from it."""

    def __init__(self, generator: Any, agent: Any, start_obs: Tensor, value_samples: int, num_skills: int,
                 rng: np.random.Generator) -> None:
        super().__init__(None, num_skills, rng)
        self.generator = generator
        self.agent = agent
        self.start_obs = start_obs
        self.value_samples = value_samples
        #: the agent as it was when the previous stage ended (docs/reference.md §7.3 step 6); None: V_last ≡ 0
        self.last_agent: Any = None

    def regret_and_value(self, z: Tensor) -> tuple[Tensor, Tensor]:
        """(Reg(z), V_current(z)) at the fixed start state: Reg(z) = V_current(z) − V_last(z)
        (docs/reference.md §7.6)."""
        s0 = self.start_obs.expand(z.shape[0], -1)
        value = self.agent.value(s0, z, self.value_samples)
        if self.last_agent is None:
            return value, value
        return value - self.last_agent.value(s0, z, self.value_samples), value

    def regret(self, z: Tensor) -> Tensor:
        """Reg(z) at the fixed start state."""
        return self.regret_and_value(z)[0]

    def generator_regret(self, z: Tensor) -> Any:
        """What the generator's ``select_skills`` is given: Reg(z) (the discrete generator: also V(z))."""
        return self.regret(z)

    def stage_ended(self, info: dict[str, float]) -> None:
        """The snapshot for the next stage's regret (after what must be measured against the old one)."""
        self.last_agent = self.agent.snapshot()

    def choose(self, buffer_ready: bool) -> tuple[np.ndarray, dict[str, float]]:
        skills, info, ended = self.generator.select_skills(buffer_ready, self.generator_regret)
        if ended:
            self.stage_ended(info)
        # The generator reports NaN for what it did not compute this epoch: leave those cells empty.
        return np.asarray(skills, np.float32), {k: v for k, v in info.items() if not math.isnan(v)}

    def observe(self, skills: np.ndarray, new_cells: np.ndarray, final_states: np.ndarray) -> dict[str, float]:
        self.generator.record_final_states(final_states)
        return {"population_weight_evenness": weight_evenness(self.generator.population_weights())}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "generator": self.generator.state_dict(),
                "last_agent": None if self.last_agent is None else self.last_agent.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.generator.load_state_dict(state["generator"])
        self.last_agent = None
        if state["last_agent"] is not None:
            self.last_agent = self.agent.snapshot()
            self.last_agent.load_state_dict(state["last_agent"])


class ContinuousRegretSkills(RegretSkills):
    """RSD with continuous skills (:class:`rsd.methods.generator.SkillGenerator`): each population member is
    credited with the cells its paths add, and at a stage's end the regret's rank correlation with those cells
    is logged, measured before the snapshot renews the regret (rsd.training.diagnostics)."""

    def stage_ended(self, info: dict[str, float]) -> None:
        info["regret_coverage_corr"] = self.generator.regret_coverage_diagnostic(self.regret)
        super().stage_ended(info)

    def observe(self, skills: np.ndarray, new_cells: np.ndarray, final_states: np.ndarray) -> dict[str, float]:
        self.generator.record_new_cells(skills, new_cells)
        return super().observe(skills, new_cells, final_states)


class DiscreteRegretSkills(RegretSkills):
    """RSD with discrete skills (:class:`rsd.methods.discrete_generator.DiscreteSkillGenerator`), whose update
    weighs each skill by its regret and by its current value: both are handed to it."""

    def generator_regret(self, z: Tensor) -> Any:
        return self.regret_and_value(z)


def skill_source(cfg: Any, method: Any, agent: Any, generator: Any, start_obs: Tensor,
                 rng: np.random.Generator) -> SkillSource:
    """The source of a run's skills: RSD's generator (continuous or discrete) where the run has one, else the
    method's prior."""
    n = cfg.trajectories_per_epoch
    if generator is None:
        return SkillSource(method, n, rng)
    kind = DiscreteRegretSkills if cfg.skill_type == "discrete" else ContinuousRegretSkills
    return kind(generator, agent, start_obs, cfg.gen_value_samples, n, rng)

